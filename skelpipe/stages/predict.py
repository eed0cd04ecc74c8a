"""``skelpipe predict``: sample V -> K -> A at one frame of a dataset episode with a trained run.

Writes the predicted keypoints (u, v, d [m], valid) and the action chunk (the dataset's action
units and names) to ``<stem>.npz`` / ``<stem>.json``, the decoded overlay video to
``<stem>_overlay.mp4``, and logs prediction beside ground truth to ``<stem>.rrd``
(default stem: ``RUN/predictions/<dataset>_ep<N>_t<T>``).
"""

from __future__ import annotations

from skelwam_model.inference.predict import PredictConfig, PredictResult, predict

from ..progress import echo

__all__ = ["PredictConfig", "PredictResult", "run"]


def run(cfg: PredictConfig) -> PredictResult:
    """Predict and write the files; prints one line per file unless quiet."""
    result = predict(cfg)
    for kind, path in result.files.items():
        echo(f"{kind}: {path}", cfg.quiet)
    return result
