"""Open-loop evaluation metrics as pure array functions (numpy in, numpy / floats out; no I/O).

Every per-clip function returns one value per step of the chunk (action steps, keypoint frames
or latent frames) with ``nan`` where the ground truth has nothing valid at that step, so that
callers average with ``nanmean`` and never count padded steps.

Units: EE position error in millimetres (actions in metres), EE rotation error in degrees
(geodesic angle between the 6-D rotations, :func:`skelpipe.robot.actions.rotation_from_6d`),
joint errors in radians (mean absolute), keypoint u / v errors in pixels of the stored frame,
d in millimetres (keypoint depth in metres), validity accuracy as a fraction, video latent MSE
in squared latent units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skelpipe.rotation6d import ROT6D_NAMES, rotation_from_6d

EE_POSITION = ("x", "y", "z")


@dataclass(frozen=True)
class ActionParts:
    """Where the parts of the action vector sit, found from its names (``skelpipe.robot.actions``).

    position: per side, the 3 indices of ``<side>.ee.x/y/z`` (m); rotation: per side, the 6 indices
    of ``<side>.ee.r11 .. r32``; joints: the indices of every other dimension (rad): the hand
    joints of an ``ee_pose`` layout, or arm and hand joints of a ``joints`` layout."""

    position: tuple[tuple[int, int, int], ...]
    rotation: tuple[tuple[int, ...], ...]
    joints: tuple[int, ...]
    layout: str

    @property
    def joint_metric(self) -> str:
        return "hand_joints" if self.layout == "ee_pose" else "joints"

    @staticmethod
    def from_names(names: tuple[str, ...] | list[str], layout: str = "ee_pose") -> ActionParts:
        index = {n: i for i, n in enumerate(names)}
        sides = []
        for n in names:
            side = n.split(".", 1)[0]
            if side not in sides:
                sides.append(side)
        position, rotation, used = [], [], set()
        if layout == "ee_pose":
            for side in sides:
                pos = [index.get(f"{side}.ee.{c}") for c in EE_POSITION]
                rot = [index.get(f"{side}.ee.{c}") for c in ROT6D_NAMES]
                if None in pos or None in rot:
                    raise ValueError(f"ee_pose actions of side {side!r} lack {side}.ee.x/y/z or the 6-D rotation")
                position.append(tuple(pos))
                rotation.append(tuple(rot))
                used.update(pos + rot)
        joints = tuple(i for i in range(len(names)) if i not in used)
        return ActionParts(tuple(position), tuple(rotation), joints, layout)


def ee_position_error_mm(pred: np.ndarray, gt: np.ndarray, parts: ActionParts) -> np.ndarray:
    """(L, D) actions (m) -> (L,) Euclidean EE position error in mm, averaged over the arms."""
    errs = [np.linalg.norm(pred[:, list(p)] - gt[:, list(p)], axis=-1) for p in parts.position]
    return 1000.0 * np.mean(errs, axis=0)


def rotation_angle_deg(r6_pred: np.ndarray, r6_gt: np.ndarray) -> np.ndarray:
    """(..., 6) and (..., 6) 6-D rotations -> (...) geodesic angle in degrees.

    Uses ``angle = 2 asin(|R_p - R_g|_F / sqrt 8)``, exact zero for equal inputs and accurate at
    small angles (unlike ``acos((tr - 1) / 2)``)."""
    with np.errstate(invalid="ignore", divide="ignore"):   # all-zero rows (padded steps) give nan
        diff = np.linalg.norm(rotation_from_6d(r6_pred) - rotation_from_6d(r6_gt), axis=(-2, -1))
    return np.degrees(2.0 * np.arcsin(np.clip(diff / np.sqrt(8.0), 0.0, 1.0)))


def ee_rotation_error_deg(pred: np.ndarray, gt: np.ndarray, parts: ActionParts) -> np.ndarray:
    """(L, D) actions -> (L,) EE rotation error in degrees, averaged over the arms."""
    errs = [rotation_angle_deg(pred[:, list(r)], gt[:, list(r)]) for r in parts.rotation]
    return np.mean(errs, axis=0)


def joint_error_rad(pred: np.ndarray, gt: np.ndarray, parts: ActionParts) -> np.ndarray:
    """(L, D) actions -> (L,) mean absolute joint error in radians."""
    return np.abs(pred[:, list(parts.joints)] - gt[:, list(parts.joints)]).mean(-1)


def action_errors(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, parts: ActionParts) -> dict[str, np.ndarray]:
    """(L, D) predicted and recorded actions (dataset units), (L,) bool valid steps ->
    {"ee_position": mm, "ee_rotation": deg, "hand_joints" | "joints": rad}, each (L,) float64
    with nan at invalid steps."""
    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    out = {}
    if parts.position:
        out["ee_position"] = ee_position_error_mm(pred, gt, parts)
        out["ee_rotation"] = ee_rotation_error_deg(pred, gt, parts)
    if parts.joints:
        out[parts.joint_metric] = joint_error_rad(pred, gt, parts)
    return {k: np.where(valid, v, np.nan) for k, v in out.items()}


def keypoint_errors(pred: np.ndarray, gt: np.ndarray, frame_valid: np.ndarray,
                    frame_size: tuple[int, int]) -> dict[str, np.ndarray]:
    """(T, 2, 21, 4) predicted and recorded keypoints (u, v fractions, d metres, valid 0/1),
    (T,) bool frames inside the episode, frame_size = (height, width) px of the stored frames ->
    {"u": px, "v": px, "d": mm, "validity_accuracy": fraction}, each (T,) float64.

    u, v, d are mean absolute errors over the points valid in the ground truth; validity accuracy
    is the fraction of all 42 points whose predicted validity (> 0.5) equals the recorded one.
    A step is nan where the frame is outside the episode (or, for u, v, d, has no valid point)."""
    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    height, width = frame_size
    gt_ok = (gt[..., 3] > 0.5) & np.asarray(frame_valid, bool)[:, None, None]      # (T, 2, 21)
    count = gt_ok.sum(axis=(1, 2))
    scale = np.array([width, height, 1000.0])
    err = np.abs(pred[..., :3] - gt[..., :3]) * scale                               # (T, 2, 21, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        mae = (err * gt_ok[..., None]).sum(axis=(1, 2)) / count[:, None]             # (T, 3)
    mae[count == 0] = np.nan
    agree = ((pred[..., 3] > 0.5) == (gt[..., 3] > 0.5)).mean(axis=(1, 2))
    agree = np.where(frame_valid, agree, np.nan)
    return {"u": mae[:, 0], "v": mae[:, 1], "d": mae[:, 2], "validity_accuracy": agree}


def latent_mse(pred: np.ndarray, gt: np.ndarray, latent_valid: np.ndarray) -> np.ndarray:
    """(C, F', H', W') predicted and encoded latents, (F',) bool -> (F',) float64 MSE per latent
    frame (nan where the latent covers frames outside the episode)."""
    d = (np.asarray(pred, np.float64) - np.asarray(gt, np.float64)) ** 2
    return np.where(latent_valid, d.mean(axis=(0, 2, 3)), np.nan)


# ---- aggregation -------------------------------------------------------------------------------

def nanmean(x: np.ndarray, axis=None):
    """Mean over the finite entries (nan where there are none), without numpy's warning."""
    x = np.asarray(x, np.float64)
    ok = np.isfinite(x)
    total = np.where(ok, x, 0.0).sum(axis=axis)
    n = ok.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, total / np.maximum(n, 1), np.nan)


def bootstrap_ci(values: np.ndarray, seed: int, resamples: int = 1000, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (one per episode; nan ignored),
    seeded. One value gives a zero-width interval; none gives (nan, nan)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(resamples, v.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))
