"""The 6-D rotation of the action vectors: the first two columns of R (Zhou et al. 2019), in the
order ``r11 r21 r31 r12 r22 r32`` (pure numpy)."""

from __future__ import annotations

import numpy as np

ROT6D_NAMES = ("r11", "r21", "r31", "r12", "r22", "r32")


def rotation_6d(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): the first two columns of R, column-major (r11 r21 r31 r12 r22 r32)."""
    R = np.asarray(R)
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def rotation_from_6d(r6: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt (the inverse of :func:`rotation_6d` on rotations)."""
    a, b = r6[..., :3], r6[..., 3:]
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - (x * b).sum(-1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=-1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)
