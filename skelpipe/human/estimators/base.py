"""The hand-estimator protocol: RGB frames in, per-hand 2-D keypoints and relative 3-D joints out.

Keypoint order is the shared 21-keypoint MANO/OpenPose order of :mod:`skelpipe.skeleton`
(MediaPipe's and WiLoR/HaMeR's orders agree index for index).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ...skeleton import NUM_KEYPOINTS

HANDEDNESS = ("left", "right")


@dataclass(frozen=True)
class HandDetection:
    """One detected hand in one frame.

    pixels: (21, 2) float64, image keypoints in pixels of the frame given to the estimator
    (OpenCV convention: (0, 0) is the centre of the top-left pixel).
    joints_rel: (21, 3) float64, hand-relative 3-D joints: camera-aligned axes (x right, y down,
    z forward), any origin, any scale (the lift rescales them to the person's hand length).
    handedness: anatomical "left" or "right" (not mirrored). score: [0, 1] confidence of the
    detection and its handedness label. keypoint_confidence: (21,) in [0, 1] or None (= score).
    """

    pixels: np.ndarray
    joints_rel: np.ndarray
    handedness: str
    score: float = 1.0
    keypoint_confidence: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "pixels", np.asarray(self.pixels, dtype=np.float64).reshape(NUM_KEYPOINTS, 2))
        object.__setattr__(self, "joints_rel",
                           np.asarray(self.joints_rel, dtype=np.float64).reshape(NUM_KEYPOINTS, 3))
        if self.handedness not in HANDEDNESS:
            raise ValueError(f"handedness must be 'left' or 'right', got {self.handedness!r}")
        if self.keypoint_confidence is not None:
            object.__setattr__(self, "keypoint_confidence",
                               np.asarray(self.keypoint_confidence, dtype=np.float64).reshape(NUM_KEYPOINTS))

    @property
    def confidence(self) -> np.ndarray:
        """(21,) per-keypoint confidence in [0, 1]."""
        if self.keypoint_confidence is None:
            return np.full(NUM_KEYPOINTS, float(self.score))
        return self.keypoint_confidence

    @property
    def is_right(self) -> bool:
        return self.handedness == "right"


@dataclass(frozen=True)
class EstimatorOptions:
    """Options every estimator factory receives (each uses the ones it understands).

    model: a model/weights file or folder (mediapipe: the .task bundle; wilor: the checkpoint
    folder). detections: replay input, a file or a folder of ``<clip stem>.json|.npz``.
    num_hands: at most this many hands per frame. min_confidence: [0, 1] detection threshold.
    extra: estimator-specific settings (json-able).
    """

    model: Path | None = None
    detections: Path | None = None
    num_hands: int = 2
    min_confidence: float = 0.5
    extra: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class EstimatorResources:
    """What one process running the estimator needs besides a CPU: GPUs (count).

    A plug-in declares it by giving its factory a ``resources(options) -> EstimatorResources``
    attribute; the Slurm and Ray executors then request ``gpus`` GPUs for every task of
    ``lift-human`` (and only for that stage). Without it an estimator is CPU-only.
    """

    gpus: int = 0


@runtime_checkable
class HandEstimator(Protocol):
    """What a plug-in implements. One instance serves one clip, frames in order.

    ``detect`` gets a C-contiguous (H, W, 3) uint8 RGB frame, its index and its time in seconds.
    ``describe`` returns json-able facts for the episode metadata and the episode identity
    (estimator name, version, model hash). ``close`` frees resources.
    """

    name: str

    def detect(self, frame: np.ndarray, index: int, timestamp_s: float) -> list[HandDetection]: ...

    def describe(self) -> dict[str, Any]: ...

    def close(self) -> None: ...


@dataclass
class EstimatorInfo:
    """A registered estimator: its name and where its factory lives (``module:attr``)."""

    name: str
    target: str
    source: str = "builtin"
    doc: str = field(default="")
