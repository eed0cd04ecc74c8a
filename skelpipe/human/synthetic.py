"""Synthetic 21-keypoint hands with known geometry, for accuracy tests and benchmarks (pure numpy).

A hand is built in its own frame (metres): wrist at the origin, fingers along -y, palm normal
+z, then articulated (per-finger flexion and spread) and scaled so that its bone chain
wrist -> middle MCP -> PIP -> DIP -> tip equals the requested hand length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..camera import Intrinsics, project_points
from ..skeleton import NUM_KEYPOINTS, hand_length

# base of each finger (MCP; thumb CMC) in the hand frame of a right hand, metres
_FINGER_BASES = np.array([
    [0.022, -0.030, 0.010],   # thumb CMC
    [0.024, -0.090, 0.000],   # index MCP
    [0.004, -0.095, 0.000],   # middle MCP
    [-0.015, -0.089, 0.000],  # ring MCP
    [-0.032, -0.079, 0.000],  # little MCP
])
# phalanx lengths (3 per finger), metres
_PHALANGES = np.array([
    [0.040, 0.032, 0.028],
    [0.042, 0.025, 0.021],
    [0.046, 0.028, 0.023],
    [0.043, 0.027, 0.022],
    [0.034, 0.020, 0.019],
])
# rest direction of each finger in the palm plane (thumb points out and up)
_FINGER_YAW = np.radians([-40.0, -8.0, 0.0, 7.0, 15.0])


def make_hand(length_m: float, flexion_rad: np.ndarray, spread_rad: np.ndarray,
              right: bool = True) -> np.ndarray:
    """One articulated hand in its own frame.

    flexion_rad: (5, 3) bend of each joint toward the palm; spread_rad: (5,) sideways.
    Returns (21, 3) metres with hand_length == length_m.
    """
    points = np.zeros((NUM_KEYPOINTS, 3))
    for f in range(5):
        base = _FINGER_BASES[f]
        points[1 + 4 * f] = base
        yaw = _FINGER_YAW[f] + spread_rad[f]
        direction = np.array([-np.sin(yaw), -np.cos(yaw), 0.0])
        axis = np.cross(direction, [0.0, 0.0, 1.0])  # bending axis in the palm plane
        pos, bend = base.copy(), 0.0
        for j in range(3):
            bend += flexion_rad[f, j]
            seg = Rotation.from_rotvec(-axis / np.linalg.norm(axis) * bend).apply(direction)
            pos = pos + _PHALANGES[f, j] * seg
            points[2 + 4 * f + j] = pos
    if not right:
        points[:, 0] *= -1.0
    return points * (length_m / hand_length(points))


@dataclass(frozen=True)
class SyntheticHands:
    """Known hands seen by a known camera, plus estimator-like (imperfect) detections.

    points_cam: (N, 21, 3) metres, the truth. pixels: (N, 21, 2) noisy projections, px.
    joints_rel: (N, 21, 3) relative joints at a wrong scale with a small rotation error.
    hand_size_m: (N,) true hand lengths. off_centre: (N,) wrist ray angle to the optical axis, rad.
    """

    points_cam: np.ndarray
    pixels: np.ndarray
    joints_rel: np.ndarray
    hand_size_m: np.ndarray
    off_centre: np.ndarray


def random_hands(num: int, intr: Intrinsics, rng: np.random.Generator,
                 depth_range_m: tuple[float, float] = (0.3, 0.9), pixel_noise_px: float = 1.0,
                 scale_error: tuple[float, float] = (0.9, 1.1),
                 rotation_error_deg: tuple[float, float] = (2.0, 5.0),
                 hand_size_range_m: tuple[float, float] = (0.16, 0.20),
                 margin_px: float = 5.0, max_tilt_deg: float = 60.0, max_flexion_rad: float = 0.7,
                 crop_bias: bool = False) -> SyntheticHands:
    """Random hands that project fully inside the image (with ``margin_px``).

    Orientation: a random in-plane roll, and a palm tilt of up to ``max_tilt_deg`` away from
    facing the camera, so strongly rotated hands are included. The estimator-like joints are the
    true wrist-relative joints, rotated by a random 2-5 degree error, times a random scale and
    shifted to an arbitrary origin (as MediaPipe's hand-centred world landmarks are).
    ``crop_bias`` adds the error of a crop-based estimator that predicts the orientation relative
    to the ray through the hand instead of the optical axis (as large as that ray's angle).
    """
    out_pts, out_px, out_rel, sizes, angles = [], [], [], [], []
    while len(out_pts) < num:
        size = rng.uniform(*hand_size_range_m)
        right = bool(rng.integers(2))
        hand = make_hand(size, rng.uniform(0.0, max_flexion_rad, (5, 3)), rng.uniform(-0.15, 0.15, 5), right)
        roll = Rotation.from_rotvec([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        tilt_axis = rng.normal(size=3)
        tilt_axis[2] = 0.0
        tilt_axis /= np.linalg.norm(tilt_axis)
        tilt = Rotation.from_rotvec(tilt_axis * np.radians(rng.uniform(0.0, max_tilt_deg)))
        flip = Rotation.from_rotvec([np.pi, 0.0, 0.0]) if rng.integers(2) else Rotation.identity()
        rot = tilt * roll * flip
        depth = rng.uniform(*depth_range_m)
        pixel = rng.uniform([0, 0], [intr.width - 1, intr.height - 1])
        ray = np.array([(pixel[0] - intr.cx) / intr.fx, (pixel[1] - intr.cy) / intr.fy, 1.0])
        wrist = ray * depth
        pts = rot.apply(hand) + wrist
        if (pts[:, 2] < 0.1).any():
            continue
        px = project_points(pts, intr)[:, :2]
        if (px < margin_px).any() or (px[:, 0] > intr.width - 1 - margin_px).any() \
                or (px[:, 1] > intr.height - 1 - margin_px).any():
            continue
        err_axis = rng.normal(size=3)
        err_axis /= np.linalg.norm(err_axis)
        err = Rotation.from_rotvec(err_axis * np.radians(rng.uniform(*rotation_error_deg)))
        if crop_bias:  # rotation taking the wrist ray to the optical axis
            unit = ray / np.linalg.norm(ray)
            axis = np.cross(unit, [0.0, 0.0, 1.0])
            if np.linalg.norm(axis) > 1e-9:
                err = err * Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.arccos(unit[2]))
        rel = err.apply(pts - pts[0]) * rng.uniform(*scale_error) + rng.normal(0, 0.02, 3)
        out_pts.append(pts)
        out_px.append(px + rng.normal(0.0, pixel_noise_px, px.shape))
        out_rel.append(rel)
        sizes.append(size)
        angles.append(np.arccos(1.0 / np.linalg.norm(ray)))
    return SyntheticHands(np.array(out_pts), np.array(out_px), np.array(out_rel),
                          np.array(sizes), np.array(angles))
