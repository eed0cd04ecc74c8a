"""The on-disk schema: LeRobot v3.0 constants, features, and the skelpipe dataset spec.

A dataset holds either human episodes or episodes of one robot configuration. Every dataset
has ``observation.keypoints`` (float32 [168], the flattened (2, 21, 4) u, v, d, valid) and the
video ``observation.images.rgb``; robot datasets add ``observation.state`` and ``action``; the
overlay stage adds the video ``observation.images.overlay``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from ..keypoints import FLAT_SIZE, KEYPOINTS_FEATURE, flat_names
from ..video_settings import VideoSettings

CODEBASE_VERSION = "v3.0"
#: Version of skelpipe's own work-area layout (``.skelpipe/``); bumped on incompatible change.
SCHEMA_VERSION = 1
WORK_DIR = ".skelpipe"

CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
CHUNK_FILE_PATTERN = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE_PATTERN + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE_PATTERN + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE_PATTERN + ".parquet"

RGB_FEATURE = "observation.images.rgb"
OVERLAY_FEATURE = "observation.images.overlay"

DEFAULT_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}

KINDS = ("robot", "human")


@dataclass(frozen=True)
class Feature:
    """A non-default feature: a 1-D numeric vector (``dtype`` float32/float64/int64) or a video.

    shape: (D,) for vectors; unit: free text for docs (e.g. "rad", "m"); names: one per element.
    """

    key: str
    dtype: str
    shape: tuple[int, ...]
    names: tuple[str, ...] | None = None
    unit: str | None = None

    def __post_init__(self) -> None:
        if "/" in self.key:
            raise ValueError(f"feature name {self.key!r} must not contain '/'")
        if self.dtype != "video" and len(self.shape) != 1:
            raise ValueError(f"feature {self.key!r} must be 1-D (Rerun's reader rejects N-D features)")
        if self.names is not None and self.dtype != "video" and len(self.names) != self.shape[0]:
            raise ValueError(f"feature {self.key!r}: {len(self.names)} names for shape {self.shape}")

    @property
    def is_video(self) -> bool:
        return self.dtype == "video"

    @staticmethod
    def vector(key: str, names: Sequence[str], dtype: str = "float32", unit: str | None = None) -> Feature:
        return Feature(key, dtype, (len(names),), tuple(names), unit)

    @staticmethod
    def video(key: str) -> Feature:
        return Feature(key, "video", (0, 0, 3), None, None)

    def to_json(self) -> dict[str, Any]:
        return {"key": self.key, "dtype": self.dtype, "shape": list(self.shape),
                "names": None if self.names is None else list(self.names), "unit": self.unit}

    @staticmethod
    def from_json(obj: Mapping[str, Any]) -> Feature:
        names = obj.get("names")
        return Feature(obj["key"], obj["dtype"], tuple(obj["shape"]),
                       None if names is None else tuple(names), obj.get("unit"))


KEYPOINTS = Feature(KEYPOINTS_FEATURE, "float32", (FLAT_SIZE,), tuple(flat_names()), "u,v: 1; d: m; valid: 0/1")


@dataclass(frozen=True)
class DatasetSpec:
    """What every episode of a dataset shares: kind, frame rate (frames/s), stored frame size
    (pixels), extra vector features, encoder settings, extra video features."""

    kind: str
    fps: int
    image_width: int
    image_height: int
    robot_type: str = "human"
    extra_features: tuple[Feature, ...] = ()
    video: VideoSettings = field(default_factory=VideoSettings)
    extra_videos: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if int(self.fps) != self.fps or self.fps <= 0:
            raise ValueError(f"fps must be a positive integer, got {self.fps!r}")

    @property
    def vector_features(self) -> tuple[Feature, ...]:
        """Non-video, non-default features in column order (extras first, then keypoints)."""
        return tuple(f for f in self.extra_features if not f.is_video) + (KEYPOINTS,)

    @property
    def video_keys(self) -> tuple[str, ...]:
        return (RGB_FEATURE,) + tuple(self.extra_videos)

    def with_video(self, key: str) -> DatasetSpec:
        if key in self.video_keys:
            return self
        return replace(self, extra_videos=tuple(self.extra_videos) + (key,))

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "fps": self.fps, "image_width": self.image_width,
                "image_height": self.image_height, "robot_type": self.robot_type,
                "extra_features": [f.to_json() for f in self.extra_features],
                "video": self.video.to_json(), "extra_videos": list(self.extra_videos)}

    @staticmethod
    def from_json(obj: Mapping[str, Any]) -> DatasetSpec:
        return DatasetSpec(obj["kind"], int(obj["fps"]), int(obj["image_width"]), int(obj["image_height"]),
                           obj.get("robot_type", "human"),
                           tuple(Feature.from_json(f) for f in obj.get("extra_features", ())),
                           VideoSettings(**obj["video"]), tuple(obj.get("extra_videos", ())))

    def differences(self, other: DatasetSpec) -> list[str]:
        """Human-readable list of what differs from ``other`` (ignoring added extra videos)."""
        a, b = self.to_json(), other.to_json()
        return [f"{k}: {a[k]!r} != {b[k]!r}" for k in a if k != "extra_videos" and a[k] != b[k]]


def video_info(spec: DatasetSpec, width: int, height: int) -> dict[str, Any]:
    """The ``info`` block of a video feature in ``meta/info.json``."""
    v = spec.video
    return {"video.height": height, "video.width": width, "video.codec": v.codec,
            "video.pix_fmt": v.pix_fmt, "video.is_depth_map": False, "video.fps": spec.fps,
            "video.channels": 3, "has_audio": False, "video.g": v.gop, "video.crf": v.crf,
            "video.preset": v.preset, "video.fast_decode": 0}


def info_features(spec: DatasetSpec, video_sizes: Mapping[str, tuple[int, int]]) -> dict[str, Any]:
    """The ``features`` dict of ``meta/info.json``: vectors, videos, then the five defaults.

    video_sizes: video key -> (width, height) in pixels of the stored video.
    """
    out: dict[str, Any] = {}
    for f in spec.vector_features:
        out[f.key] = {"dtype": f.dtype, "shape": list(f.shape), "names": list(f.names) if f.names else None}
        if f.unit:
            out[f.key]["info"] = {"unit": f.unit}
    for key, (w, h) in video_sizes.items():
        out[key] = {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                    "info": video_info(spec, w, h)}
    out.update({k: dict(v) for k, v in DEFAULT_FEATURES.items()})
    return out


def data_path(chunk: int, file: int) -> str:
    return DATA_PATH.format(chunk_index=chunk, file_index=file)


def video_path(key: str, chunk: int, file: int) -> str:
    return VIDEO_PATH.format(video_key=key, chunk_index=chunk, file_index=file)


def episodes_path(chunk: int, file: int) -> str:
    return EPISODES_PATH.format(chunk_index=chunk, file_index=file)
