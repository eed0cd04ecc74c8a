"""Synthetic two-hand skeletons in camera space, projected with the project's own camera model."""

from __future__ import annotations

import numpy as np

from skelpipe.camera import Intrinsics
from skelpipe.keypoints import from_uvd

#: Finger directions in the hand plane (radians from "up") and lengths of the 4 segments (metres).
_FINGER_ANGLES = (-1.1, -0.45, -0.12, 0.2, 0.5)
_SEGMENTS = ((0.04, 0.035, 0.03, 0.025),) + ((0.095, 0.045, 0.028, 0.022),) * 4


def flat_hand(centre_m: tuple[float, float, float], mirror: bool = False,
              tilt_depth_m: float = 0.0) -> np.ndarray:
    """(21, 3) camera-frame points in metres of a spread hand facing the camera, wrist at
    ``centre_m``; fingers point up (-y). ``tilt_depth_m``: extra depth per metre up the hand."""
    points = np.zeros((21, 3))
    points[0] = centre_m
    sign = -1.0 if mirror else 1.0
    for f, (angle, segments) in enumerate(zip(_FINGER_ANGLES, _SEGMENTS)):
        direction = np.array([sign * np.sin(angle), -np.cos(angle), 0.0])
        position = np.array(centre_m, dtype=np.float64)
        for s, length in enumerate(segments):
            position = position + length * direction
            point = position.copy()
            point[2] += tilt_depth_m * (centre_m[1] - point[1])
            points[1 + 4 * f + s] = point
    return points


def project_hands(points_m: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(2, 21, 3) camera-frame metres -> (2, 21, 4) canonical keypoints (u, v, d, valid)."""
    uvd = intr.project_uvd(points_m.reshape(-1, 3)).reshape(2, 21, 3)
    return from_uvd(uvd, np.ones((2, 21), dtype=bool))


def two_hands(intr: Intrinsics, depth_m: float = 0.5) -> np.ndarray:
    """(2, 21, 4) keypoints of a left and a right hand side by side at ``depth_m``."""
    left = flat_hand((-0.09, 0.08, depth_m), mirror=True)
    right = flat_hand((0.09, 0.08, depth_m))
    return project_hands(np.stack([left, right]), intr)


def textured_frame(width: int, height: int, seed: int = 0) -> np.ndarray:
    """(H, W, 3) uint8 smooth colour gradients with soft blobs: a camera-like test image."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    image = np.zeros((height, width, 3))
    for c in range(3):
        fx, fy, phase = rng.uniform(0.5, 3.0), rng.uniform(0.5, 3.0), rng.uniform(0, 6.28)
        image[..., c] = 110 + 60 * np.sin(fx * 6.28 * xx / width + phase) * np.cos(fy * 6.28 * yy / height)
    return np.clip(image, 0, 255).astype(np.uint8)
