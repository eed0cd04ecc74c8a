"""A clip's detections -> lifted keypoint rows, in frame order, in memory bounded by a window.

The metric lift's smoothness prior couples every frame of a hand track, so the exact fit is one
solve over the whole clip, and its inputs (the detections, ~1.6 kB a frame) and its state (~12 kB
a hand-frame at the solver's peak) grow with the clip. :class:`StreamingLift` bounds both: it
tracks hand identities online and fits at most ``FitWindow.frames`` frames at once. A clip of up
to that many frames is fitted whole, exactly as before. A longer one is fitted in overlapping
windows: each window keeps the frames it owns and fits ``context`` frames of its neighbours on
each side only to anchor its ends, so every kept frame has at least ``context`` frames of real
data on both sides (except at the clip's ends). The prior's pull fades within a few frames, so
the kept frames match the whole-clip fit closely (docs/estimators.md gives the measured difference).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..camera import Intrinsics
from ..keypoints import empty, from_uvd
from ..skeleton import NUM_KEYPOINTS
from .estimators.base import HandDetection
from .lift import HandObservations, LiftSettings, lift_hands
from .tracks import HandTracker, TrackerSettings


@dataclass(frozen=True)
class FitWindow:
    """frames: the most frames one fit holds (a clip up to this long is fitted whole). context:
    frames fitted on each side of a window's own frames, then discarded (< frames / 4)."""

    frames: int = 1024
    context: int = 64

    def __post_init__(self) -> None:
        if self.context < 1 or 4 * self.context >= self.frames:
            raise ValueError(f"fit window: need 1 <= context < frames / 4, got {self.context} / {self.frames}")


@dataclass(frozen=True)
class LiftedFrames:
    """Rows for frames [first, first + n). keypoints (n, 2, 21, 4) float32 (u, v, d metres,
    valid); rmse_px (n, 2) and scale (n, 2) float32 (0 where the hand is not lifted); fit_rmse_px
    (n, 2) float64, the same RMSE unrounded, NaN where the hand is not lifted."""

    first: int
    keypoints: np.ndarray
    rmse_px: np.ndarray
    scale: np.ndarray
    fit_rmse_px: np.ndarray

    def __len__(self) -> int:
        return len(self.keypoints)


def lift_frames(detections: Sequence[Sequence[HandDetection]], slots: np.ndarray, tracks: np.ndarray,
                first: int, intr: Intrinsics, hand_size_per_slot: np.ndarray,
                settings: LiftSettings) -> LiftedFrames:
    """Fit the hand-frames of consecutive frames [first, first + T) at once.

    detections: T frames of detections; slots / tracks (T, 2) int: the detection index and track id
    in each (left, right) slot, -1 = none; hand_size_per_slot (2,) metres."""
    num = len(detections)
    frame_idx, slot_idx = np.nonzero(slots >= 0)
    chosen = [detections[t][slots[t, s]] for t, s in zip(frame_idx, slot_idx)]
    obs = HandObservations(
        pixels=np.array([d.pixels for d in chosen]).reshape(-1, NUM_KEYPOINTS, 2),
        confidence=np.array([d.confidence for d in chosen]).reshape(-1, NUM_KEYPOINTS),
        joints_rel=np.array([d.joints_rel for d in chosen]).reshape(-1, NUM_KEYPOINTS, 3),
        hand_size_m=hand_size_per_slot[slot_idx], track=tracks[frame_idx, slot_idx], frame=first + frame_idx)
    result = lift_hands(obs, intr, settings)
    keypoints = empty(num)
    rmse = np.zeros((num, 2), dtype=np.float32)
    scale = np.zeros((num, 2), dtype=np.float32)
    fit_rmse = np.full((num, 2), np.nan)
    if len(obs):
        uvd = intr.project_uvd(np.nan_to_num(result.points_cam, nan=-1.0).reshape(-1, 3))
        uvd = uvd.reshape(len(obs), NUM_KEYPOINTS, 3)
        valid = np.repeat(result.ok[:, None], NUM_KEYPOINTS, axis=1)
        keypoints[frame_idx, slot_idx] = from_uvd(uvd, valid)
        rmse[frame_idx, slot_idx] = np.where(result.ok, result.rmse_px, 0.0)
        scale[frame_idx, slot_idx] = np.where(result.ok, result.scale, 0.0)
        fit_rmse[frame_idx, slot_idx] = np.where(result.ok, result.rmse_px, np.nan)
    return LiftedFrames(first, keypoints, rmse, scale, fit_rmse)


class StreamingLift:
    """Feed each frame's detections with :meth:`add` and call :meth:`finish` after the last; both
    return the frames whose rows are final, in order, each frame exactly once. Holds at most
    ``window.frames`` frames of detections. Tracking and fitting both run when a window is full
    (or at :meth:`finish`), so adding a frame costs a list append."""

    def __init__(self, intr: Intrinsics, hand_size_per_slot: np.ndarray, settings: LiftSettings,
                 window: FitWindow = FitWindow(), tracker: TrackerSettings = TrackerSettings()):
        self.intr, self.hand_size, self.settings, self.window = intr, np.asarray(hand_size_per_slot), settings, window
        self.tracker = HandTracker(tracker)
        self._dets: list[Sequence[HandDetection]] = []   # frames [self._start, self._start + len)
        self._slots = np.zeros((0, 2), dtype=np.int64)   # tracked so far: the first len(_slots) of _dets
        self._tracks = np.zeros((0, 2), dtype=np.int64)
        self._start = 0       # first buffered frame
        self._emitted = 0     # first frame not yet returned
        self.windows = 0      # fits made so far

    def add(self, detections: Sequence[HandDetection]) -> list[LiftedFrames]:
        out = [self._fit(final=False)] if len(self._dets) == self.window.frames else []   # the clip goes on
        self._dets.append(detections)
        return out

    def finish(self) -> list[LiftedFrames]:
        return [self._fit(final=True)] if self._dets else []

    def _fit(self, final: bool) -> LiftedFrames:
        self.windows += 1
        slots, tracks = self.tracker.update(self._dets[len(self._slots):])
        self._slots, self._tracks = np.concatenate([self._slots, slots]), np.concatenate([self._tracks, tracks])
        fitted = lift_frames(self._dets, self._slots, self._tracks, self._start, self.intr, self.hand_size,
                             self.settings)
        end = self.tracker.frame if final else self.tracker.frame - self.window.context
        keep = slice(self._emitted - self._start, end - self._start)
        rows = LiftedFrames(self._emitted, fitted.keypoints[keep], fitted.rmse_px[keep], fitted.scale[keep],
                            fitted.fit_rmse_px[keep])
        self._emitted = end
        if not final:                                      # the next window starts `context` before `end`
            drop = end - self.window.context - self._start
            del self._dets[:drop]
            self._slots, self._tracks = self._slots[drop:], self._tracks[drop:]
            self._start += drop
        return rows
