"""``replay``: detections read from a file, so WiLoR/HaMeR outputs computed elsewhere (or exact
synthetic detections) can be lifted here. Formats (docs/estimators.md):

JSON::

    {"format": "skelpipe.detections", "version": 1,
     "image_width": 1280, "image_height": 720,            # optional, checked against the clip
     "frames": [{"index": 0, "hands": [{"handedness": "right", "score": 0.98,   # or "timestamp_s": 0.0
                                        "keypoints_px": [[x, y] * 21],
                                        "joints_rel": [[x, y, z] * 21],
                                        "keypoint_confidence": [c * 21]}]}]}   # last one optional

A frame is named by ``index`` (0-based) or ``timestamp_s`` (seconds from the clip's first frame,
matched to the nearest frame at the clip's frame rate). Every detection must match a frame of the
clip (``allow_unmatched`` in the options: dropped with a counted warning instead).

NPZ, one row per detected hand: ``frame_index`` (M,) int (or ``timestamp_s`` (M,) float), ``keypoints_px`` (M, 21, 2) px,
``joints_rel`` (M, 21, 3) any scale, ``handedness`` (M,) "left"/"right" strings or 0/1 (1 =
right), ``score`` (M,) and optionally ``keypoint_confidence`` (M, 21), ``image_size`` (2,) = (W, H).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import BadInput
from ...hashing import file_sha256
from ...progress import warn
from .base import HANDEDNESS, EstimatorOptions, HandDetection

FORMAT = "skelpipe.detections"
VERSION = 1
HAND_KEYS = ("handedness", "keypoints_px", "joints_rel")
NPZ_KEYS = ("keypoints_px", "joints_rel", "handedness")


@dataclass
class Detections:
    """A detections file, read: detections keyed by frame ``index`` or by ``timestamp_s`` (one of
    the two; keys are ints or floats). image_size: (W, H) or None."""

    by_index: dict[int, list[HandDetection]]
    by_time: dict[float, list[HandDetection]]
    image_size: tuple[int, int] | None

    def indexed(self, fps: float | None) -> dict[int, list[HandDetection]]:
        """Detections by frame index; times go to the nearest frame at ``fps`` (frames/s)."""
        if not self.by_time:
            return self.by_index
        out: dict[int, list[HandDetection]] = {k: list(v) for k, v in self.by_index.items()}
        for t, dets in self.by_time.items():
            out.setdefault(int(np.floor(t * fps + 0.5)), []).extend(dets)
        return out


def detections_file_for(clip: Path, detections: Path | None) -> Path:
    """Where the replay detections of ``clip`` are: the given file, ``<folder>/<clip stem>.json|.npz``
    or, with no option, ``<clip stem>.detections.json|.npz`` beside the clip."""
    if detections is not None and Path(detections).is_file():
        return Path(detections)
    if detections is not None and Path(detections).is_dir():
        candidates = [Path(detections) / f"{clip.stem}{ext}" for ext in (".json", ".npz")]
    elif detections is not None:
        raise BadInput(detections, "replay detections not found")
    else:
        candidates = [clip.with_name(f"{clip.stem}.detections{ext}") for ext in (".json", ".npz")]
    for c in candidates:
        if c.is_file():
            return c
    raise BadInput(clip, "no replay detections for this clip (looked for "
                         + ", ".join(str(c) for c in candidates) + "; see docs/estimators.md)")


def load_detections(path: Path) -> Detections:
    """Read a detections file. Raises BadInput (naming the frame and every key a detection lacks)."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".npz":
            return _load_npz(path)
        return _load_json(path)
    except BadInput:
        raise
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise BadInput(path, f"not a usable detections file ({exc.__class__.__name__}: {exc})") from None


def _hand(path: Path, where: str, **fields: Any) -> HandDetection:
    try:
        return HandDetection(**fields)
    except (ValueError, TypeError) as exc:
        raise BadInput(path, f"{where}: {exc}") from None


def _load_json(path: Path) -> Detections:
    obj = json.loads(path.read_text())
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise BadInput(path, f"not a detections file (expected \"format\": \"{FORMAT}\")")
    if int(obj.get("version", 0)) != VERSION:
        raise BadInput(path, f"detections version {obj.get('version')!r}, this skelpipe reads {VERSION}")
    by_index: dict[int, list[HandDetection]] = {}
    by_time: dict[float, list[HandDetection]] = {}
    problems: list[str] = []
    for f, frame in enumerate(obj.get("frames", [])):
        has_index, has_time = "index" in frame, "timestamp_s" in frame
        name = (f"frames[{f}] (index {frame['index']})" if has_index else
                f"frames[{f}] (timestamp_s {frame['timestamp_s']})" if has_time else f"frames[{f}]")
        if has_index == has_time:
            problems.append(f"{name}: give exactly one of index or timestamp_s")
            continue
        hands = []
        for j, h in enumerate(frame.get("hands", [])):
            missing = [k for k in HAND_KEYS if k not in h]
            if missing:
                problems.append(f"{name} hands[{j}]: missing {', '.join(missing)}")
                continue
            hands.append(_hand(path, f"{name} hands[{j}]", pixels=h["keypoints_px"], joints_rel=h["joints_rel"],
                               handedness=str(h["handedness"]).lower(), score=float(h.get("score", 1.0)),
                               keypoint_confidence=h.get("keypoint_confidence")))
        if has_index:
            by_index.setdefault(int(frame["index"]), []).extend(hands)
        else:
            by_time.setdefault(float(frame["timestamp_s"]), []).extend(hands)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise BadInput(path, problems[0] + more)
    size = (int(obj["image_width"]), int(obj["image_height"])) if "image_width" in obj else None
    return Detections(by_index, by_time, size)


def _load_npz(path: Path) -> Detections:
    with np.load(path, allow_pickle=False) as z:
        keys = set(z.files)
        missing = [k for k in NPZ_KEYS if k not in keys]
        if not {"frame_index", "timestamp_s"} & keys:
            missing.insert(0, "frame_index (or timestamp_s)")
        if missing:
            raise BadInput(path, f"missing arrays: {', '.join(missing)}")
        timed = "frame_index" not in keys
        when = (z["timestamp_s"].astype(np.float64) if timed else z["frame_index"].astype(np.int64)).reshape(-1)
        pixels, joints = z["keypoints_px"], z["joints_rel"]
        hand = z["handedness"]
        score = z["score"] if "score" in z else np.ones(len(when))
        conf = z["keypoint_confidence"] if "keypoint_confidence" in z else None
        size = tuple(int(v) for v in z["image_size"]) if "image_size" in z else None
    if hand.dtype.kind in "iub":
        labels = [HANDEDNESS[int(v)] for v in hand]
    else:
        labels = [str(v).lower() for v in hand]
    out: dict[Any, list[HandDetection]] = {}
    for m, f in enumerate(when):
        key = float(f) if timed else int(f)
        out.setdefault(key, []).append(_hand(path, f"row {m} ({'timestamp_s' if timed else 'frame_index'} {key})",
                                             pixels=pixels[m], joints_rel=joints[m], handedness=labels[m],
                                             score=float(score[m]),
                                             keypoint_confidence=None if conf is None else conf[m]))
    return Detections({} if timed else out, out if timed else {}, size)


def save_detections(path: Path, frames: Sequence[Sequence[HandDetection]],
                    image_size: tuple[int, int] | None = None) -> Path:
    """Write per-frame detections (frame i = ``frames[i]``) as JSON or NPZ (by the suffix)."""
    path = Path(path)
    if path.suffix.lower() == ".npz":
        rows = [(i, d) for i, dets in enumerate(frames) for d in dets]
        arrays: dict[str, Any] = {
            "frame_index": np.array([i for i, _ in rows], dtype=np.int64),
            "keypoints_px": np.array([d.pixels for _, d in rows]).reshape(-1, 21, 2),
            "joints_rel": np.array([d.joints_rel for _, d in rows]).reshape(-1, 21, 3),
            "handedness": np.array([d.handedness for _, d in rows], dtype="U5"),
            "score": np.array([d.score for _, d in rows], dtype=np.float64),
            "keypoint_confidence": np.array([d.confidence for _, d in rows]).reshape(-1, 21),
        }
        if image_size is not None:
            arrays["image_size"] = np.array(image_size, dtype=np.int64)
        np.savez(path, **arrays)
        return path
    obj: dict[str, Any] = {"format": FORMAT, "version": VERSION}
    if image_size is not None:
        obj["image_width"], obj["image_height"] = int(image_size[0]), int(image_size[1])
    obj["frames"] = [{"index": i, "hands": [{
        "handedness": d.handedness, "score": float(d.score),
        "keypoints_px": d.pixels.tolist(), "joints_rel": d.joints_rel.tolist(),
        **({} if d.keypoint_confidence is None else {"keypoint_confidence": d.keypoint_confidence.tolist()}),
    } for d in dets]} for i, dets in enumerate(frames) if dets]
    path.write_text(json.dumps(obj) + "\n")
    return path


class ReplayEstimator:
    """Serves the detections of one clip from a file, by frame index (or time at ``fps``).

    After the last frame, :meth:`describe` checks that every detection matched a frame: if none
    did, or some did not and ``allow_unmatched`` is off, it raises BadInput; with it on, the
    unmatched ones are counted (``unmatched_detections``) and warned about.
    """

    name = "replay"

    def __init__(self, path: Path, min_confidence: float = 0.0, num_hands: int = 2,
                 fps: float | None = None, allow_unmatched: bool = False):
        self.path = Path(path)
        loaded = load_detections(self.path)
        if loaded.by_time and not fps:
            raise BadInput(self.path, "detections by timestamp_s need the clip's frame rate")
        self._frames, self.image_size = loaded.indexed(fps), loaded.image_size
        self._keyed_by = "timestamp_s" if loaded.by_time else "index"
        self._min_confidence = min_confidence
        self._num_hands = num_hands
        self._allow_unmatched = allow_unmatched
        self._frames_seen = 0
        self._sha256 = file_sha256(self.path)

    def detect(self, frame: np.ndarray, index: int, timestamp_s: float) -> list[HandDetection]:
        if self.image_size is not None and frame is not None and \
                (frame.shape[1], frame.shape[0]) != tuple(self.image_size):
            raise BadInput(self.path, f"detections are for {self.image_size[0]}x{self.image_size[1]} frames, "
                                      f"the clip is {frame.shape[1]}x{frame.shape[0]}")
        self._frames_seen = max(self._frames_seen, int(index) + 1)
        hands = [d for d in self._frames.get(int(index), []) if d.score >= self._min_confidence]
        return sorted(hands, key=lambda d: -d.score)[: self._num_hands]

    def unmatched(self) -> tuple[int, int, list[int]]:
        """(detections matching no frame seen so far, all detections, their frame indices)."""
        total = sum(len(v) for v in self._frames.values())
        outside = sorted(i for i in self._frames if self._frames[i] and not 0 <= i < self._frames_seen)
        return sum(len(self._frames[i]) for i in outside), total, outside

    def describe(self) -> dict[str, Any]:
        n_out, total, frames = self.unmatched()
        if n_out:
            n = self._frames_seen
            by = " (by timestamp_s at the clip's frame rate)" if self._keyed_by == "timestamp_s" else ""
            what = (f"{n_out} of {total} detections match no frame of the clip ({n} frames, indices 0..{n - 1}; "
                    f"unmatched at frame{'s' if len(frames) > 1 else ''}{by} "
                    f"{', '.join(map(str, frames[:3]))}{' ...' if len(frames) > 3 else ''})")
            if n_out == total:
                raise BadInput(self.path, f"no detection matches a frame of the clip: {what}; are the indices "
                                          "1-based, or the times from another clock?")
            if not self._allow_unmatched:
                raise BadInput(self.path, f"{what}; pass --allow-unmatched to drop them with a warning")
            warn(f"{self.path}: dropped {what}")
        return {"name": self.name, "file": self.path.name, "sha256": self._sha256,
                "keyed_by": self._keyed_by, "unmatched_detections": n_out}

    def close(self) -> None:
        pass


def create(options: EstimatorOptions, clip: Path | None) -> ReplayEstimator:
    """Factory for the registry: reads the detections of ``clip`` (see :func:`detections_file_for`).
    ``options.extra``: ``min_confidence`` (default 0), ``allow_unmatched`` (default False)."""
    # replay thresholds only if asked: exact synthetic detections must all pass
    extra = dict(options.extra)
    min_conf = float(extra.get("min_confidence", 0.0))
    if clip is None and (options.detections is None or not Path(options.detections).is_file()):
        raise BadInput(options.detections, "replay without a clip needs a detections file")
    path = Path(options.detections) if clip is None else detections_file_for(Path(clip), options.detections)
    fps = None
    if clip is not None and Path(clip).is_file():
        from ...video import probe

        rate = probe(clip).fps
        fps = float(round(rate)) if rate > 0 else None  # the stage's frame times are index / round(fps)
    return ReplayEstimator(path, min_conf, options.num_hands, fps, bool(extra.get("allow_unmatched", False)))
