"""PyAV video decode and encode: contiguous RGB uint8 frames in and out.

Encoding: constant frame rate, time base ``1/fps``, frame ``i`` has PTS ``i`` (i.e. ``i / fps``
seconds), no B-frames (Rerun's viewer needs that), fixed GOP, yuv420p. H.264 (libx264) by
default, AV1 (libsvtav1) selectable. Every encoder setting and the encoder and decoder thread
counts are fixed, so output bytes are reproducible on any machine.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from .errors import BadInput
from .video_settings import VideoSettings

#: Decoder threads: fixed, so decoding never depends on the machine's core count.
DECODE_THREADS = 2
#: swscale threads of every pixel-format conversion (RGB <-> YUV). PyAV 18's default (0: one
#: slice thread per core) ties the conversion to the machine's core count and to a known slice
#: race (PyAV #2431); one thread is independent of both.
SCALE_THREADS = 1


def round_trip(rgb: np.ndarray, settings: VideoSettings = VideoSettings(), fps: int = 10) -> np.ndarray:
    """One (H, W, 3) uint8 RGB frame written as the first frame (a keyframe) of an in-memory video
    at ``fps`` with ``settings`` and decoded again: the chroma subsampling and quantisation a
    keyframe of a dataset video carries (H, W even)."""
    buf = io.BytesIO()
    with VideoWriter(buf, rgb.shape[1], rgb.shape[0], fps, settings) as writer:
        writer.write(rgb)
    buf.seek(0)
    with av.open(buf, mode="r") as container:
        return next(container.decode(video=0)).to_ndarray(format="rgb24")


@dataclass(frozen=True)
class VideoInfo:
    """What a video file holds: size in pixels, frame rate (frames/s), frame count, codec name."""

    width: int
    height: int
    fps: float
    num_frames: int
    codec: str


class VideoWriter:
    """Streams RGB frames into an mp4 (a path, or an in-memory ``io.BytesIO``). Use as a context
    manager; frame i gets PTS i / fps."""

    def __init__(self, path: str | Path | io.BytesIO, width: int, height: int, fps: int,
                 settings: VideoSettings = VideoSettings()):
        if width % 2 or height % 2:
            raise ValueError(f"yuv420p needs even frame sizes, got {width}x{height}")
        in_memory = isinstance(path, io.BytesIO)
        self.path = path if in_memory else Path(path)
        self.width, self.height, self.fps = int(width), int(height), int(fps)
        self._container = av.open(path if in_memory else str(self.path), mode="w", format="mp4")
        stream = self._container.add_stream(settings.encoder, rate=self.fps, options=settings.options())
        stream.width, stream.height = self.width, self.height
        stream.pix_fmt = settings.pix_fmt
        stream.time_base = Fraction(1, self.fps)
        stream.codec_context.time_base = Fraction(1, self.fps)
        stream.codec_context.thread_count = 1  # bytes must not depend on the machine's core count
        stream.codec_context.thread_type = "SLICE"
        self._stream = stream
        self.count = 0

    def write(self, rgb: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 RGB frame."""
        if rgb.shape != (self.height, self.width, 3) or rgb.dtype != np.uint8:
            raise ValueError(f"expected ({self.height}, {self.width}, 3) uint8, got {rgb.shape} {rgb.dtype}")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame = frame.reformat(format=self._stream.codec_context.pix_fmt, threads=SCALE_THREADS)
        frame.pts = self.count
        frame.time_base = Fraction(1, self.fps)
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.count += 1

    def close(self) -> None:
        if self._container is None:
            return
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()
        self._container = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        elif self._container is not None:
            self._container.close()
            self._container = None


def probe(path: str | Path) -> VideoInfo:
    """Read size, frame rate and frame count of the first video stream. Raises BadInput."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(path, "video file not found")
    try:
        with av.open(str(path)) as c:
            if not c.streams:
                raise BadInput(path, "has no frames (an empty video file: no streams)")
            if not c.streams.video:
                raise BadInput(path, "has no video stream")
            s = c.streams.video[0]
            cc = s.codec_context
            if cc is None or not cc.width or not cc.height:
                raise BadInput(path, "video stream has no usable codec parameters (damaged?)")
            n = s.frames
            if not n:
                n = sum(1 for p in c.demux(s) if p.size)  # packets, no decode
            if not n:
                raise BadInput(path, "has no frames")
            rate = s.average_rate or s.guessed_rate or 0
            return VideoInfo(int(cc.width), int(cc.height), float(rate), int(n), cc.name)
    except BadInput:
        raise
    except (av.error.FFmpegError, UnicodeDecodeError) as exc:
        raise BadInput(path, f"not a readable video ({exc.__class__.__name__})") from None


def iter_frames(path: str | Path, start: int = 0, count: int | None = None) -> Iterator[np.ndarray]:
    """Decode frames ``start .. start+count`` (by decode order of a constant-rate file) as
    contiguous (H, W, 3) uint8 RGB arrays. Streams: one frame in memory at a time."""
    path = Path(path)
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, FileNotFoundError) as exc:
        raise BadInput(path, f"not a readable video ({exc.__class__.__name__})") from None
    with container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        stream.codec_context.thread_count = DECODE_THREADS  # pinned, not "one per core"
        fps = stream.average_rate
        if start > 0 and fps:
            # seek to the keyframe before the wanted frame, then decode forward
            target = int(Fraction(start, 1) / fps / stream.time_base)
            container.seek(target, stream=stream, backward=True, any_frame=False)
        index = None
        emitted = 0
        for frame in _decode_checked(container, stream, path):
            if frame.pts is not None and fps and stream.time_base:
                index = int(round(float(frame.pts * stream.time_base * fps)))
            else:
                index = 0 if index is None else index + 1
            if index < start:
                continue
            if count is not None and emitted >= count:
                break
            yield np.ascontiguousarray(frame.reformat(format="rgb24", threads=SCALE_THREADS).to_ndarray())
            emitted += 1


def _decode_checked(container, stream, path: Path) -> Iterator:
    """Decoded frames of ``stream``; damaged data (the decoder gives up) is a BadInput naming
    ``path`` and how many frames decoded before it."""
    count = 0
    try:
        for frame in container.decode(stream):
            yield frame
            count += 1
    except (av.error.FFmpegError, AttributeError) as exc:
        raise BadInput(path, f"video is damaged after frame {count} ({exc.__class__.__name__}: the decoder "
                             f"cannot read on)") from None


class ConcatRemux:
    """Appends mp4s that share codec parameters to ``output`` one at a time, without re-encoding
    (so a pack holds one input open at a time, whatever the number of inputs).

    Every input must have frame i at PTS i in time base 1/fps. :meth:`append` returns the frame
    count of the input; the frames of input k start at ``sum(counts[:k]) / fps`` in the output.
    Use as a context manager (or call :meth:`close`): the output is complete once closed.
    """

    def __init__(self, output: Path):
        self.output = output
        self._out = av.open(str(output), mode="w", format="mp4")
        self._ostream = None
        self._offset = 0  # ticks of the output time base before the next input

    def append(self, path: Path) -> int:
        """Mux every packet of ``path`` after the inputs so far; returns its frame count."""
        try:
            inp = av.open(str(path))
        except (av.error.FFmpegError, OSError) as exc:
            raise BadInput(path, f"not a readable video ({exc.__class__.__name__})") from None
        with inp:
            if not inp.streams.video:
                raise BadInput(path, "has no video stream")
            istream = inp.streams.video[0]
            if self._ostream is None:
                self._ostream = self._out.add_stream_from_template(istream, opaque=True)
                self._ostream.time_base = istream.time_base
            n = 0
            for packet in _demux_checked(inp, istream, path):
                if packet.dts is None and packet.pts is None:
                    continue  # flush packet
                pts = packet.pts
                packet.pts = pts + self._offset
                packet.dts = (packet.dts if packet.dts is not None else pts) + self._offset
                packet.stream = self._ostream
                self._out.mux(packet)
                n += 1
            self._offset += n * _frames_per_tick(istream)
        return n

    def close(self) -> None:
        self._out.close()

    def __enter__(self) -> ConcatRemux:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def concat_remux(inputs: list[Path], output: Path) -> list[int]:
    """Concatenate mp4s that share codec parameters into ``output`` without re-encoding
    (:class:`ConcatRemux`). Returns the frame count of each input."""
    with ConcatRemux(output) as out:
        return [out.append(path) for path in inputs]


def _demux_checked(container, stream, path: Path):
    """Packets of ``stream``; a damaged container (truncated, garbage) is a BadInput naming ``path``."""
    try:
        yield from container.demux(stream)
    except av.error.FFmpegError as exc:
        raise BadInput(path, f"video is damaged or truncated ({exc.__class__.__name__})") from None


def _frames_per_tick(stream) -> int:
    """Ticks of the stream time base per frame (1 when time base is 1/fps)."""
    fps = stream.average_rate or stream.guessed_rate
    if not fps:
        return 1
    return max(1, int(round(1 / float(fps * stream.time_base))))
