"""Structured 2.5-D keypoints: the ``(T, 2, 21, 4)`` array of ``(u, v, d, valid)``.

- ``u = x / W``, ``v = y / H`` in the pixel grid of the stored frames, pixel centres at
  ``x + 0.5`` convention NOT applied: ``x`` is the OpenCV pixel coordinate (0 = centre of the
  first pixel). Not clipped: out-of-frame points keep values outside [0, 1].
- ``d``: camera-space depth (z along the optical axis) in metres.
- ``valid``: 1.0 or 0.0. A point with ``d <= 0`` or any non-finite value is invalid.
  Invalid points are stored canonically as ``(0, 0, 0, 0)``.

Training normalisation (the paper): standardise u, v, d with fixed statistics shared by human
and robot data, no clipping; zero-fill invalid points after normalisation; validity becomes
``m = -0.5 / +0.5``. :func:`denormalise` is the exact inverse on canonical arrays.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .skeleton import HANDS, KEYPOINT_NAMES, NUM_HANDS, NUM_KEYPOINTS

if TYPE_CHECKING:                    # the statistics type lives with the datasets they come from
    from .dataset.stats import KeypointStats

CHANNELS: tuple[str, ...] = ("u", "v", "d", "valid")
KEYPOINTS_FEATURE = "observation.keypoints"
FLAT_SIZE = NUM_HANDS * NUM_KEYPOINTS * len(CHANNELS)  # 168


def flat_names() -> list[str]:
    """Per-element names of the flattened (2, 21, 4) vector: ``left.wrist.u`` ..."""
    return [f"{HANDS[h]}.{KEYPOINT_NAMES[k]}.{c}"
            for h in range(NUM_HANDS) for k in range(NUM_KEYPOINTS) for c in CHANNELS]


def validity_gate() -> np.ndarray:
    """(168,) int64: for each element of the flat vector, the index of the ``valid`` element that
    says whether it holds a measurement (``u``, ``v``, ``d``), or -1 for the ``valid`` elements
    themselves (always measured). Used for valid-only statistics."""
    idx = np.arange(FLAT_SIZE)
    channel = idx % len(CHANNELS)
    return np.where(channel == 3, -1, idx - channel + 3).astype(np.int64)


def empty(num_frames: int) -> np.ndarray:
    """All-invalid keypoints, (T, 2, 21, 4) float32 zeros."""
    return np.zeros((num_frames, NUM_HANDS, NUM_KEYPOINTS, 4), dtype=np.float32)


def from_uvd(uvd: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Assemble canonical keypoints from (..., 3) ``(u, v, d)`` and a (...,) validity mask.

    Points with ``d <= 0`` or non-finite values become invalid; invalid points are zeroed.
    Returns (..., 4) float32.
    """
    uvd = np.asarray(uvd, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool) & np.isfinite(uvd).all(axis=-1) & (uvd[..., 2] > 0)
    out = np.zeros(uvd.shape[:-1] + (4,), dtype=np.float32)
    out[..., :3] = np.where(ok[..., None], uvd, 0.0)
    out[..., 3] = ok
    return out


def canonicalise(kp: np.ndarray) -> np.ndarray:
    """Enforce the invariants on (..., 4) keypoints (d <= 0 -> invalid, invalid -> zeros)."""
    kp = np.asarray(kp)
    return from_uvd(kp[..., :3], kp[..., 3] > 0.5)


def to_flat(kp: np.ndarray) -> np.ndarray:
    """(T, 2, 21, 4) -> (T, 168) float32, the on-disk layout of ``observation.keypoints``."""
    kp = np.asarray(kp, dtype=np.float32)
    return kp.reshape(kp.shape[:-3] + (FLAT_SIZE,))


def from_flat(flat: np.ndarray) -> np.ndarray:
    """(T, 168) -> (T, 2, 21, 4) float32."""
    flat = np.asarray(flat, dtype=np.float32)
    return flat.reshape(flat.shape[:-1] + (NUM_HANDS, NUM_KEYPOINTS, 4))


def valid_points(kp: np.ndarray) -> np.ndarray:
    """(..., 4) keypoints -> (N, 3) float64 ``(u, v, d)`` of the valid ones."""
    kp = np.asarray(kp)
    return kp[kp[..., 3] > 0.5][:, :3].astype(np.float64)


def normalise(kp: np.ndarray, stats: KeypointStats) -> np.ndarray:
    """(..., 4) canonical keypoints -> (..., 4) model inputs (standardised u, v, d; m = +-0.5)."""
    kp = np.asarray(kp, dtype=np.float32)
    valid = kp[..., 3:4] > 0.5
    mean = np.asarray(stats.mean, dtype=np.float32)
    std = np.asarray(stats.std, dtype=np.float32)
    coords = np.where(valid, (kp[..., :3] - mean) / std, 0.0)
    m = np.where(valid, 0.5, -0.5)
    return np.concatenate([coords, m], axis=-1).astype(np.float32)


def denormalise(x: np.ndarray, stats: KeypointStats) -> np.ndarray:
    """Exact inverse of :func:`normalise`: m > 0 -> valid; invalid points -> zeros."""
    x = np.asarray(x, dtype=np.float32)
    valid = x[..., 3:4] > 0
    mean = np.asarray(stats.mean, dtype=np.float32)
    std = np.asarray(stats.std, dtype=np.float32)
    coords = np.where(valid, x[..., :3] * std + mean, 0.0)
    return np.concatenate([coords, valid.astype(np.float32)], axis=-1).astype(np.float32)
