"""Time, not frames: every dataset is seen at the preset's control rate (``ClipConfig.control_hz``).

Clip strides and horizons count control steps (real: 30 Hz, so stride 6 = 0.2 s and the clip
spans 2.4 s). A dataset recorded at another frame rate is resampled to the control rate when
clips are cut: control step ``j`` is at time ``j / hz``, i.e. at source position
``p_j = j * fps / hz``. Video takes the nearest source frame; keypoints and actions are linearly
interpolated between the two bracketing frames. A keypoint stays valid only if every frame it is
interpolated from (with a non-zero weight) is valid, so masks are preserved, never invented.
Pure array functions, plus one streaming frame iterator (one frame held at a time).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

_EPS = 1e-9


def needs_resampling(fps: float, hz: float) -> bool:
    return abs(float(fps) - float(hz)) > 1e-6


def control_length(frames: int, fps: float, hz: float) -> int:
    """Control steps an episode of ``frames`` source frames covers: floor((frames-1) hz / fps) + 1."""
    if frames <= 0:
        return 0
    if not needs_resampling(fps, hz):
        return int(frames)
    return int(np.floor((frames - 1) * hz / fps + _EPS)) + 1


def source_positions(steps: int, fps: float, hz: float) -> np.ndarray:
    """(steps,) float64 source-frame position of each control step: j * fps / hz."""
    return np.arange(steps, dtype=np.float64) * (float(fps) / float(hz))


def nearest_frames(steps: int, fps: float, hz: float, frames: int) -> np.ndarray:
    """(steps,) int64 nearest source frame of each control step (video), within [0, frames)."""
    return np.minimum(np.floor(source_positions(steps, fps, hz) + 0.5 + _EPS).astype(np.int64), frames - 1)


def _brackets(positions: np.ndarray, frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lo = np.clip(np.floor(positions + _EPS).astype(np.int64), 0, frames - 1)
    hi = np.minimum(lo + 1, frames - 1)
    w = np.clip(positions - lo, 0.0, 1.0)
    w[np.abs(w) < _EPS] = 0.0
    return lo, hi, w


def resample_linear(values: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(N, ...) values -> (M, ...) at fractional ``positions`` (linear; dtype kept)."""
    values = np.asarray(values)
    lo, hi, w = _brackets(positions, len(values))
    w = w.reshape((-1,) + (1,) * (values.ndim - 1))
    out = values[lo].astype(np.float64) * (1 - w) + values[hi].astype(np.float64) * w
    return out.astype(values.dtype)


def resample_keypoints(kp: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(N, 2, 21, 4) canonical keypoints (u, v, d, valid) -> (M, 2, 21, 4) at ``positions``.

    u, v, d are linear between the bracketing frames; a point is valid iff the frames it uses
    (weight > 0) are valid; invalid points are all zeros, as in the canonical layout."""
    kp = np.asarray(kp, dtype=np.float32)
    lo, hi, w = _brackets(positions, len(kp))
    valid_lo, valid_hi = kp[lo, ..., 3] > 0.5, kp[hi, ..., 3] > 0.5                  # (M, 2, 21)
    wb = w[:, None, None]
    valid = np.where(wb <= 0, valid_lo, np.where(wb >= 1, valid_hi, valid_lo & valid_hi))
    coords = kp[lo, ..., :3] * (1 - wb[..., None]) + kp[hi, ..., :3] * wb[..., None]
    coords = np.where(valid[..., None], coords, 0.0)
    return np.concatenate([coords, valid[..., None].astype(np.float32)], axis=-1).astype(np.float32)


def iter_resampled(frames: Iterable[np.ndarray], indices: np.ndarray) -> Iterator[np.ndarray]:
    """Stream the source frames once and yield ``frames[indices[k]]`` for non-decreasing indices
    (a frame may repeat or be skipped); holds one frame."""
    indices = np.asarray(indices, dtype=np.int64)
    k = 0
    for i, frame in enumerate(frames):
        while k < len(indices) and indices[k] == i:
            yield frame
            k += 1
        if k == len(indices):
            return
    if k < len(indices):
        raise ValueError(f"the video ended before frame {indices[k]}")


def resampling_note(name: str, fps: float, hz: float) -> str:
    """The one line a run prints for a dataset that is resampled."""
    return (f"{name}: {fps:g} fps resampled to the {hz:g} Hz control rate (nearest frame for video, "
            "linear for keypoints and actions, masks kept)")
