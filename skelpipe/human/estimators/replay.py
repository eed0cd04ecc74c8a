"""``replay``: detections read from a file, so WiLoR/HaMeR outputs computed elsewhere (or exact
synthetic detections) can be lifted here. Formats (docs/estimators.md):

JSON::

    {"format": "skelpipe.detections", "version": 1,
     "image_width": 1280, "image_height": 720,            # optional, checked against the clip
     "frames": [{"index": 0, "hands": [{"handedness": "right", "score": 0.98,
                                        "keypoints_px": [[x, y] * 21],
                                        "joints_rel": [[x, y, z] * 21],
                                        "keypoint_confidence": [c * 21]}]}]}   # last one optional

NPZ, one row per detected hand: ``frame_index`` (M,) int, ``keypoints_px`` (M, 21, 2) px,
``joints_rel`` (M, 21, 3) any scale, ``handedness`` (M,) "left"/"right" strings or 0/1 (1 =
right), ``score`` (M,) and optionally ``keypoint_confidence`` (M, 21), ``image_size`` (2,) = (W, H).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ...errors import BadInput
from ...hashing import file_sha256
from .base import HANDEDNESS, EstimatorOptions, HandDetection

FORMAT = "skelpipe.detections"
VERSION = 1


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


def load_detections(path: Path) -> tuple[dict[int, list[HandDetection]], tuple[int, int] | None]:
    """Read a detections file -> ({frame index: detections}, (W, H) or None). Raises BadInput."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".npz":
            return _load_npz(path)
        return _load_json(path)
    except BadInput:
        raise
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise BadInput(path, f"not a usable detections file ({exc.__class__.__name__}: {exc})") from None


def _load_json(path: Path):
    obj = json.loads(path.read_text())
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise BadInput(path, f"not a detections file (expected \"format\": \"{FORMAT}\")")
    if int(obj.get("version", 0)) != VERSION:
        raise BadInput(path, f"detections version {obj.get('version')!r}, this skelpipe reads {VERSION}")
    out: dict[int, list[HandDetection]] = {}
    for frame in obj.get("frames", []):
        hands = []
        for h in frame.get("hands", []):
            hands.append(HandDetection(pixels=h["keypoints_px"], joints_rel=h["joints_rel"],
                                       handedness=str(h["handedness"]).lower(), score=float(h.get("score", 1.0)),
                                       keypoint_confidence=h.get("keypoint_confidence")))
        out.setdefault(int(frame["index"]), []).extend(hands)
    size = (int(obj["image_width"]), int(obj["image_height"])) if "image_width" in obj else None
    return out, size


def _load_npz(path: Path):
    with np.load(path, allow_pickle=False) as z:
        frame_index = z["frame_index"].astype(np.int64).reshape(-1)
        pixels, joints = z["keypoints_px"], z["joints_rel"]
        hand = z["handedness"]
        score = z["score"] if "score" in z else np.ones(len(frame_index))
        conf = z["keypoint_confidence"] if "keypoint_confidence" in z else None
        size = tuple(int(v) for v in z["image_size"]) if "image_size" in z else None
    if hand.dtype.kind in "iub":
        labels = [HANDEDNESS[int(v)] for v in hand]
    else:
        labels = [str(v).lower() for v in hand]
    out: dict[int, list[HandDetection]] = {}
    for m, f in enumerate(frame_index):
        out.setdefault(int(f), []).append(HandDetection(
            pixels[m], joints[m], labels[m], float(score[m]), None if conf is None else conf[m]))
    return out, size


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
    """Serves the detections of one clip from a file, by frame index."""

    name = "replay"

    def __init__(self, path: Path, min_confidence: float = 0.0, num_hands: int = 2):
        self.path = Path(path)
        self._frames, self.image_size = load_detections(self.path)
        self._min_confidence = min_confidence
        self._num_hands = num_hands
        self._sha256 = file_sha256(self.path)

    def detect(self, frame: np.ndarray, index: int, timestamp_s: float) -> list[HandDetection]:
        if self.image_size is not None and frame is not None and \
                (frame.shape[1], frame.shape[0]) != tuple(self.image_size):
            raise BadInput(self.path, f"detections are for {self.image_size[0]}x{self.image_size[1]} frames, "
                                      f"the clip is {frame.shape[1]}x{frame.shape[0]}")
        hands = [d for d in self._frames.get(int(index), []) if d.score >= self._min_confidence]
        return sorted(hands, key=lambda d: -d.score)[: self._num_hands]

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "file": self.path.name, "sha256": self._sha256}

    def close(self) -> None:
        pass


def create(options: EstimatorOptions, clip: Path | None) -> ReplayEstimator:
    """Factory for the registry: reads the detections of ``clip`` (see :func:`detections_file_for`)."""
    # replay thresholds only if asked: exact synthetic detections must all pass
    min_conf = float(dict(options.extra).get("min_confidence", 0.0))
    if clip is None and (options.detections is None or not Path(options.detections).is_file()):
        raise BadInput(options.detections, "replay without a clip needs a detections file")
    path = Path(options.detections) if clip is None else detections_file_for(Path(clip), options.detections)
    return ReplayEstimator(path, min_conf, options.num_hands)
