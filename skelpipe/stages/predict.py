"""``skelpipe predict``: sample V -> K -> A at one frame of a dataset episode with a trained run.

Writes the predicted keypoints (u, v, d [m], valid) and the action chunk (the dataset's action
units and names) to ``<stem>.npz`` / ``<stem>.json``, the decoded overlay video to
``<stem>_overlay.mp4`` (``_rgb.mp4`` for RGB conditions), and logs prediction beside ground
truth to ``<stem>.rrd`` (default stem: ``RUN/predictions/<dataset>_ep<N>_t<T>``).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from skelwam_model.inference.predict import PredictConfig, PredictResult, predict

from ..dataset.reader import DatasetReader
from ..progress import echo
from ..video import VideoWriter
from ..viz import log_prediction, video_name

__all__ = ["PredictConfig", "PredictResult", "run_predict", "write_prediction"]


def default_out(cfg: PredictConfig) -> Path:
    return Path(cfg.run) / "predictions" / f"{Path(cfg.dataset).name}_ep{cfg.episode}_t{cfg.frame}.rrd"


def run_predict(cfg: PredictConfig) -> PredictResult:
    """Predict and write the files; prints one line per file unless quiet."""
    result = predict(cfg)
    files = write_prediction(result, Path(cfg.out) if cfg.out else default_out(cfg), cfg)
    for kind, path in files.items():
        echo(f"{kind}: {path}", cfg.quiet)
    return replace(result, files=files)


def write_prediction(res: PredictResult, rrd: Path, cfg: PredictConfig) -> dict[str, Path]:
    """``<stem>.npz``, ``<stem>.json``, ``<stem>_<video>.mp4`` and the ``.rrd``; returns the paths."""
    rrd = rrd if rrd.suffix == ".rrd" else rrd.with_suffix(".rrd")
    rrd.parent.mkdir(parents=True, exist_ok=True)
    stem = rrd.with_suffix("")
    npz = stem.with_suffix(".npz")
    arrays = dict(keypoint_frames=res.keypoint_frames, actions=res.actions, action_frames=res.action_frames,
                  action_names=np.array(res.action_names), video=res.video)
    if res.keypoints is not None:
        arrays["keypoints"] = res.keypoints
    np.savez(npz, **arrays)
    summary = stem.with_suffix(".json")
    keypoints = None if res.keypoints is None else {
        "shape": list(res.keypoints.shape), "channels": ["u", "v", "d", "valid"],
        "units": ["1 (x / width)", "1 (y / height)", "m", "1"], "frames": res.keypoint_frames.tolist()}
    summary.write_text(json.dumps({
        "run": str(cfg.run), "dataset": str(cfg.dataset), "episode": cfg.episode, "frame": cfg.frame,
        "seed": cfg.seed, "condition": res.condition,
        "video": res.video_feature, "keypoints": keypoints,
        "actions": {"shape": list(res.actions.shape), "names": list(res.action_names),
                    "unit": res.action_unit, "frames": res.action_frames.tolist(),
                    "values": res.actions.tolist()}}, indent=2) + "\n")
    mp4 = Path(f"{stem}_{video_name(res.video_feature)}.mp4")
    stride = int(res.keypoint_frames[1] - res.keypoint_frames[0]) if len(res.keypoint_frames) > 1 else 1
    h, w = res.video.shape[1:3]
    with VideoWriter(mp4, w, h, max(1, round(res.control_hz / stride))) as vw:
        for frame in res.video:
            vw.write(np.ascontiguousarray(frame))
    log_prediction(res, rrd, DatasetReader(cfg.dataset), cfg.episode, res.control_hz)
    return {"rrd": rrd, "npz": npz, "json": summary, "video": mp4}
