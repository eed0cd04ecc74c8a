"""`skelpipe synth-world` end to end (subprocess CLI): robot bags -> ingest-robot, human clips +
replay detections -> lift-human, overlays; the datasets validate and hold the world's truth."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from skelpipe.bench.rollout import fk_keypoints
from skelpipe.bench.world import load_rig
from skelpipe.dataset import DatasetReader
from skelpipe.robot.embodiment import load_embodiment
from skelpipe.robot.rig import RigModel


def skelpipe(*args):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "skelpipe.cli", *args], capture_output=True, text=True, env=env,
                          timeout=600)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("world") / "w"
    r = skelpipe("synth-world", "--out", str(out), "--task", "reach_grasp", "--episodes", "1",
                 "--robot-variations", "workspace", "--human-variations", "swapped", "--world-seed", "3", "-q")
    assert r.returncode == 0, r.stderr
    return out


def test_robot_dataset_validates_and_matches_the_world(world):
    robot = world / "datasets" / "robot"
    r = skelpipe("validate", str(robot))
    assert r.returncode == 0, r.stdout
    record = json.loads((world / "world.json").read_text())
    (key, ep), = record["robot"].items()
    assert key == "reach_grasp-workspace-000" and ep["success"] and ep["ik_reached"]
    assert set(ep["events"]) == {"grasp"} and 0 < ep["events"]["grasp"] < ep["frames"]   # the goal moments
    reader = DatasetReader(robot)
    assert reader.num_episodes == 1 and reader.tasks() == ["pick up the red block"]
    kp = reader.keypoints(0)
    state = reader.column(0, "observation.state")
    assert len(kp) >= ep["frames"] - 2 and kp[..., 3].all()
    # keypoints from the bag (TF, CameraInfo, joints) equal the world's own FK + projection
    expected = fk_keypoints(RigModel(load_embodiment("fr3_xhand")), load_rig(world / "rig.yaml"), state)
    np.testing.assert_allclose(kp[..., :3], expected[..., :3], atol=2e-5)
    assert (robot / "videos" / "observation.images.overlay").is_dir()


def test_human_episode_lifts_to_the_renderer_joints(world):
    human = world / "datasets" / "human"
    assert skelpipe("validate", str(human)).returncode == 0
    reader = DatasetReader(human)
    kp = reader.keypoints(0)[:, 1]  # right hand
    truth = np.load(world / "raw" / "human" / "reach_grasp-swapped-000.truth.npz")["points_cam"]
    assert kp[:, :, 3].all() and not reader.keypoints(0)[:, 0, :, 3].any()
    intr = reader.intrinsics(0)
    u, v, d = kp[..., 0] * intr.width, kp[..., 1] * intr.height, kp[..., 2]
    depth_err = np.abs(d - truth[..., 2]) / truth[..., 2]
    px_true = truth[..., :2] / truth[..., 2:] * [intr.fx, intr.fy] + [intr.cx, intr.cy]
    px_err = np.hypot(u - px_true[..., 0], v - px_true[..., 1])
    # the thresholds of tests/human/test_human_stage.py (1 px noise, hand ~1 m from the camera)
    assert np.median(depth_err) < 0.01 and np.median(px_err) < 1.0
    pts = np.stack([(u - intr.cx) / intr.fx * d, (v - intr.cy) / intr.fy * d, d], -1)
    assert np.median(np.linalg.norm(pts - truth, axis=-1)) < 0.01
    assert (human / "videos" / "observation.images.overlay").is_dir()


def test_regenerating_gives_identical_bytes(world, tmp_path):
    again = tmp_path / "again"
    r = skelpipe("synth-world", "--out", str(again), "--task", "reach_grasp", "--episodes", "1",
                 "--robot-variations", "workspace", "--human-variations", "swapped", "--world-seed", "3", "-q",
                 "--no-datasets")
    assert r.returncode == 0, r.stderr
    files = sorted(p.relative_to(again) for p in (again / "raw").rglob("*") if p.is_file())
    assert len(files) == 6  # bag + metadata, clip + detections + truth, camera.yaml
    for f in files + [Path("rig.yaml")]:
        assert (again / f).read_bytes() == (world / f).read_bytes(), f


def test_bad_rig_fails_cleanly(tmp_path):
    r = skelpipe("synth-world", "--out", str(tmp_path / "w"), "--rig", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "rig file not found" in r.stderr
    assert not (tmp_path / "w").exists()
