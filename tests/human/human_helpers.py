"""Helpers for the human tests: real mp4 clips written with PyAV and synthetic replay detections."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from skelpipe.camera import Intrinsics
from skelpipe.human.estimators.base import HandDetection
from skelpipe.human.synthetic import make_hand
from skelpipe.video import VideoWriter

WIDTH, HEIGHT, FPS = 320, 240, 30
INTR = Intrinsics(300.0, 300.0, 159.5, 119.5, WIDTH, HEIGHT)


def write_clip(path: Path, frames: int, width: int = WIDTH, height: int = HEIGHT, fps: int = FPS) -> Path:
    """A real h264 clip whose frames are flat colours that change with the index."""
    with VideoWriter(path, width, height, fps) as vw:
        for i in range(frames):
            rgb = np.empty((height, width, 3), dtype=np.uint8)
            rgb[:] = ((7 * i) % 256, 90, 200)
            vw.write(rgb)
    return path


def two_hand_motion(frames: int, hand_size_m: float = 0.18, seed: int = 0):
    """Known two-hand motion: (T, 2, 21, 3) metres in the camera frame, slot 0 left, 1 right."""
    rng = np.random.default_rng(seed)
    hands = [make_hand(hand_size_m, rng.uniform(0, 0.5, (5, 3)), rng.uniform(-0.1, 0.1, 5), right=bool(s))
             for s in range(2)]
    t = np.arange(frames) / FPS
    out = np.zeros((frames, 2, 21, 3))
    for s in range(2):
        base = np.array([-0.12 if s == 0 else 0.12, 0.08, 0.55 + 0.1 * s])
        for i, ti in enumerate(t):
            rot = Rotation.from_rotvec([0.3 * np.sin(ti), 0.2 * np.cos(ti), 0.1 * ti])
            wrist = base + np.array([0.03 * np.sin(2 * ti), 0.02 * np.cos(ti), 0.05 * np.sin(ti)])
            out[i, s] = rot.apply(hands[s]) + wrist
    return out


def detections_from_truth(points_cam: np.ndarray, intr: Intrinsics, seed: int = 1,
                          pixel_noise_px: float = 0.5) -> list[list[HandDetection]]:
    """Estimator-like detections of (T, 2, 21, 3) truth: noisy pixels, rescaled joints, labels."""
    rng = np.random.default_rng(seed)
    frames = []
    for pts in points_cam:
        dets = []
        for s in (1, 0):  # order by "score", not by hand
            px = intr.project(pts[s])[:, :2] + rng.normal(0, pixel_noise_px, (21, 2))
            rel = (pts[s] - pts[s].mean(0)) * 1.07
            dets.append(HandDetection(px, rel, "right" if s else "left", 0.95))
        frames.append(dets)
    return frames
