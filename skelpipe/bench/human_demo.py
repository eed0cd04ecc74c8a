"""Human demonstrations: the same scripted tasks performed by the rendered human hand, written as
an mp4 clip plus replay detections (``skelpipe.human.estimators.replay`` format) with
estimator-like errors, and the renderer's exact metric joints for checking the lift.

Detection noise (:class:`EstimatorNoise`): Gaussian pixel noise on the exact projections; the
relative 3-D joints get a per-clip scale error, a per-frame rotation error of a few degrees about
a random axis and an arbitrary origin (as MediaPipe's world landmarks or WiLoR's joints do).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..camera import Intrinsics, transform_points
from ..human.estimators.base import HandDetection
from ..human.estimators.replay import save_detections
from ..video import VideoWriter
from .configs import EstimatorNoise
from .episode import EpisodeTrace, human_frames, simulate_plan
from .script import Planner
from .world import Rig, Scene


def plan_human_demo(planner: Planner, scene: Scene, rng: np.random.Generator) -> EpisodeTrace:
    """The scripted task with the human hand from a jittered start pose."""
    start = planner.start_pose(scene)
    start[:3, 3] += rng.uniform(-0.04, 0.04, 3)
    return simulate_plan(scene, planner.hand, planner.plan(scene, start))


def camera_joints(rig: Rig, trace: EpisodeTrace) -> np.ndarray:
    """(T, 21, 3) metres: the hand's keypoints in the camera optical frame (the lift's truth)."""
    T = len(trace.keypoints)
    return transform_points(rig.T_camera_base, trace.keypoints.reshape(-1, 3)).reshape(T, 21, 3)


def detections(points_cam: np.ndarray, intr: Intrinsics, noise: EstimatorNoise,
               rng: np.random.Generator) -> list[list[HandDetection]]:
    """Estimator-like detections of (T, 21, 3) camera-frame joints: one right hand per frame."""
    scale = rng.uniform(*noise.scale)
    origin = rng.normal(0.0, 0.02, 3)
    out = []
    for pts in points_cam:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        err = Rotation.from_rotvec(axis * np.radians(rng.uniform(*noise.rotation_deg)))
        rel = err.apply(pts - pts[0]) * scale + origin
        px = intr.project(pts)[:, :2] + rng.normal(0.0, noise.pixel_px, (21, 2))
        out.append([HandDetection(px, rel, "right", 0.97)])
    return out


def write_calibration(path: Path, intr: Intrinsics) -> Path:
    """The rig camera as a ROS ``camera_calibration`` YAML (what ``lift-human --intrinsics`` reads)."""
    import yaml

    path.write_text(yaml.safe_dump({
        "image_width": intr.width, "image_height": intr.height, "camera_name": "bench_rig",
        "camera_matrix": {"rows": 3, "cols": 3, "data": intr.K.reshape(-1).tolist()},
        "distortion_model": "plumb_bob", "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0.0] * 5}}))
    return path


def write_human_clip(folder: Path, key: str, rig: Rig, trace: EpisodeTrace, hand_length_m: float, fps: int,
                     noise: EstimatorNoise, rng: np.random.Generator) -> Path:
    """Write ``key.mp4``, ``key.detections.json`` and ``key.truth.npz`` (``points_cam`` (T, 21, 3)
    metres, ``success``) into ``folder``; each file via a temporary name. Returns the clip path."""
    folder = Path(folder)
    clip = folder / f"{key}.mp4"
    tmp = folder / f".{key}.partial.mp4"
    intr = rig.intrinsics
    with VideoWriter(tmp, intr.width, intr.height, fps) as vw:
        for rgb in human_frames(rig, trace, hand_length_m):
            vw.write(rgb)
    pts = camera_joints(rig, trace)
    det_tmp = folder / f".{key}.partial.json"
    save_detections(det_tmp, detections(pts, intr, noise, rng), image_size=(intr.width, intr.height))
    truth_tmp = folder / f".{key}.truth.partial.npz"
    with open(truth_tmp, "wb") as f:
        np.savez(f, points_cam=pts, success=np.array(trace.success), stages=np.array(json.dumps(trace.stages)))
    det_tmp.rename(folder / f"{key}.detections.json")
    truth_tmp.rename(folder / f"{key}.truth.npz")
    tmp.rename(clip)
    return clip

