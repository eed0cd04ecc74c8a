"""``skelpipe demo`` end-to-end (the README's first command): every dataset it leaves validates,
the held-out robot episode is not the training one, and the run is evaluated on it."""

from __future__ import annotations

import json
import math

import numpy as np
import torch

from skelpipe.dataset.reader import DatasetReader
from skelpipe.dataset.validate import validate
from skelpipe.stages.demo import DemoConfig, run_demo


def test_demo_makes_valid_datasets_and_evaluates_on_a_held_out_episode(tmp_path):
    torch.set_num_threads(1)
    made = run_demo(DemoConfig(tmp_path / "demo", workers=1, quiet=True, train_steps=3))
    for name in ("robot", "robot_heldout", "human"):
        assert validate(made[name]) == [], name
        assert (tmp_path / "demo" / f"{name}.rrd").stat().st_size > 0
    train_kp = DatasetReader(made["robot"]).keypoints(0)
    heldout_kp = DatasetReader(made["robot_heldout"]).keypoints(0)
    n = min(len(train_kp), len(heldout_kp))
    assert np.abs(train_kp[:n, ..., :2] - heldout_kp[:n, ..., :2]).max() > 0.01  # another trajectory
    report = json.loads((made["eval"] / "eval.json").read_text())
    for key in ("action.ee_position", "keypoint.u", "video.latent_mse"):
        assert math.isfinite(report["metrics"][key]["mean"]) and report["metrics"][key]["mean"] > 0, key
