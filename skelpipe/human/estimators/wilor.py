"""``wilor`` (optional): an adapter for a locally installed WiLoR-mini with user-supplied weights.

Nothing is downloaded: ``--model DIR`` must hold ``pretrained_models/`` with the four files
WiLoR-mini would otherwise fetch (``wilor_final.ckpt``, ``detector.pt``, ``MANO_RIGHT.pkl`` (MANO
is licensed: register at the MANO site yourself), ``mano_mean_params.npz``).

Conventions (see ../shared/design/hands-notes.md §3): WiLoR's 21 joints are in OpenPose order,
which is ours. Left hands are flipped in the crop; WiLoR-mini mirrors ``pred_keypoints_3d`` back
(x -> -x), so the joints are camera-aligned for both hands. ``pred_keypoints_2d`` are full-image
pixels (its weak-perspective camera); we keep them as the 2-D observations and ``pred_keypoints_3d``
as ``joints_rel`` and let the metric lift replace WiLoR's approximate camera.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ...errors import BadInput, MissingDependency
from .base import EstimatorOptions, EstimatorResources, HandDetection

REQUIRED_FILES = ("wilor_final.ckpt", "detector.pt", "MANO_RIGHT.pkl", "mano_mean_params.npz")


def check_weights(folder: Path | None) -> Path:
    """The WiLoR-mini weights folder (containing ``pretrained_models/``). Raises BadInput."""
    if folder is None:
        raise BadInput(None, "the wilor estimator needs --model DIR with pretrained_models/"
                             f"{{{','.join(REQUIRED_FILES)}}} (nothing is downloaded)")
    folder = Path(folder)
    missing = [f for f in REQUIRED_FILES if not (folder / "pretrained_models" / f).is_file()]
    if missing:
        raise BadInput(folder, "WiLoR weights incomplete, missing pretrained_models/" + ", ".join(missing))
    return folder


class WiLoREstimator:
    """Runs WiLoR-mini's detector + WiLoR per frame (image mode; no temporal state)."""

    name = "wilor"

    def __init__(self, weights: Path | None, device: str = "cpu", min_confidence: float = 0.3,
                 num_hands: int = 2):
        try:
            import torch
            from wilor_mini.pipelines.wilor_hand_pose3d_estimation_pipeline import (
                WiLorHandPose3dEstimationPipeline,
            )
        except ImportError as exc:
            raise MissingDependency(None, f"the wilor estimator needs WiLoR-mini installed locally ({exc})") from None
        self.weights = check_weights(weights)
        self._pipe = WiLorHandPose3dEstimationPipeline(device=torch.device(device), dtype=torch.float32,
                                                       wilor_pretrained_dir=str(self.weights), verbose=False)
        self._min_confidence = min_confidence
        self._num_hands = num_hands

    def detect(self, frame: np.ndarray, index: int, timestamp_s: float) -> list[HandDetection]:
        outputs = self._pipe.predict(np.ascontiguousarray(frame), hand_conf=self._min_confidence)
        out = []
        for hand in outputs:
            preds = hand.get("wilor_preds")
            if preds is None:
                continue
            out.append(HandDetection(np.asarray(preds["pred_keypoints_2d"]).reshape(21, 2),
                                     np.asarray(preds["pred_keypoints_3d"]).reshape(21, 3),
                                     "right" if int(round(float(hand["is_right"]))) == 1 else "left", 1.0))
        return out[: self._num_hands]

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "runtime": "WiLoR-mini", "weights": str(self.weights)}

    def close(self) -> None:
        self._pipe = None


def create(options: EstimatorOptions, clip: Path | None) -> WiLoREstimator:
    """Factory for the registry; ``extra`` may set ``device`` (default "cpu")."""
    extra = dict(options.extra)
    return WiLoREstimator(options.model, extra.get("device", "cpu"),
                          float(extra.get("min_confidence", 0.3)), options.num_hands)


def _resources(options: EstimatorOptions) -> EstimatorResources:
    """One GPU when ``extra`` sets a CUDA ``device`` (the Slurm and Ray executors request it)."""
    return EstimatorResources(gpus=1 if str(dict(options.extra).get("device", "cpu")).startswith("cuda") else 0)


create.resources = _resources
