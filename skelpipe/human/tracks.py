"""Hand identity through a clip: which detection is the left hand and which the right, per frame.

Detections are linked to tracks by image position (Hungarian matching on the wrist/centroid
distance in units of hand size). Each track accumulates a handedness vote (an exponential
average of +score for "right", -score for "left"). Per frame, the visible tracks get distinct
slots (0 = left, 1 = right) maximising ``sum(vote * slot sign) + continuity bonus`` for
keeping last frame's slot, so one frame of label flicker never swaps the hands; only sustained
contrary labels (evidence) do. Pure numpy/scipy, no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import permutations

import numpy as np

from .estimators.base import HandDetection

SLOT_SIGN = (-1.0, 1.0)  # left, right


@dataclass(frozen=True)
class TrackerSettings:
    """vote_rate: weight of a new label in the vote (0-1]. continuity: bonus for keeping a slot
    (in vote units; a swap needs the votes to contradict the slots by more than half of it per
    track). max_jump: gate, hand sizes moved per frame. max_gap: frames a lost track is kept."""

    vote_rate: float = 0.2
    continuity: float = 1.0
    max_jump: float = 1.5
    max_gap: int = 15


@dataclass
class _Track:
    ident: int
    centre: np.ndarray
    size: float
    vote: float
    last_frame: int
    slot: int | None = None


@dataclass(frozen=True)
class HandAssignment:
    """Per frame and slot: the detection index (-1 = none) and the track id (-1 = none).

    detection: (T, 2) int64; track: (T, 2) int64; swaps: frames where a track changed slot.
    """

    detection: np.ndarray
    track: np.ndarray
    swaps: tuple[int, ...] = field(default=())


def centres_and_sizes(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """pixels (K, 21, 2) of K detections -> centres (K, 2) (the mean of the wrist and the keypoint
    centroid, px; NaN without finite keypoints) and sizes (K,) (bounding-box diagonal, >= 1 px)."""
    finite = np.isfinite(pixels).all(-1)                                 # (K, 21)
    count = finite.sum(1)
    safe = np.where(finite[..., None], pixels, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = safe.sum(1) / count[:, None]
    lo = np.where(finite[..., None], pixels, np.inf).min(1)
    hi = np.where(finite[..., None], pixels, -np.inf).max(1)
    wrist = np.where(finite[:, :1], pixels[:, 0], mean)
    centre = np.where(count[:, None] > 0, 0.5 * (wrist + mean), np.nan)
    size = np.where(count > 0, np.maximum(np.linalg.norm(np.where(count[:, None] > 0, hi - lo, 0.0), axis=-1), 1.0),
                    1.0)
    return centre, size


class HandTracker:
    """Online hand identity: feed the frames' detections in order with :meth:`update`, any number
    of frames per call; it keeps only the live tracks (those seen within ``max_gap`` frames), so memory is flat in clip length."""

    def __init__(self, settings: TrackerSettings = TrackerSettings()):
        from scipy.optimize import linear_sum_assignment  # on first use, like lift.py's scipy

        self._match = linear_sum_assignment
        self.settings = settings
        self.frame = 0                       # index of the next frame
        self._tracks: list[_Track] = []
        self._next_id = 0
        self._swaps: list[int] = []

    @property
    def swaps(self) -> tuple[int, ...]:
        """Frames where a track changed slot, so far."""
        return tuple(sorted(set(self._swaps)))

    def update(self, frames: Sequence[Sequence[HandDetection]]) -> tuple[np.ndarray, np.ndarray]:
        """Slots (left, right) of the next frames' detections, in order: ((T, 2) detection index,
        (T, 2) track id), -1 = none. At most the 2 best-scored detections of a frame are used."""
        orders = [sorted(range(len(dets)), key=lambda i: -dets[i].score)[:2] for dets in frames]
        pixels = np.array([dets[i].pixels for dets, order in zip(frames, orders) for i in order], float)
        centres, sizes = centres_and_sizes(pixels.reshape(-1, 21, 2))   # one call for all frames' hands
        first = np.concatenate([[0], np.cumsum([len(order) for order in orders])]).astype(int)
        det_out = np.full((len(frames), 2), -1, dtype=np.int64)
        trk_out = np.full((len(frames), 2), -1, dtype=np.int64)
        for k, (dets, order) in enumerate(zip(frames, orders)):
            hands = slice(first[k], first[k + 1])
            self._step(dets, order, centres[hands], sizes[hands], det_out[k], trk_out[k])
        return det_out, trk_out

    def _step(self, dets: Sequence[HandDetection], order: list[int], centres: np.ndarray, sizes: np.ndarray,
              det_out: np.ndarray, trk_out: np.ndarray) -> None:
        """One frame: match its hands (``order``: detection indices, best first; their centres
        (n, 2) px and sizes (n,) px) to the live tracks and fill det_out / trk_out (2,)."""
        settings, t = self.settings, self.frame
        self.frame += 1
        live = [tr for tr in self._tracks if t - tr.last_frame <= settings.max_gap]
        self._tracks = live
        matched: dict[int, _Track] = {}
        if live and order:
            diff = centres[None, :, :] - np.array([tr.centre for tr in live])[:, None, :]   # (live, dets, 2)
            sq = diff * diff
            cost = np.sqrt(sq[..., 0] + sq[..., 1]) / np.maximum(np.array([tr.size for tr in live])[:, None],
                                                                 sizes[None, :])
            cost[~np.isfinite(cost)] = 1e9
            rows, cols = self._match(cost)
            for r, c in zip(rows, cols):
                if cost[r, c] <= settings.max_jump * (1 + t - live[r].last_frame):
                    matched[c] = live[r]
        visible: list[tuple[int, _Track]] = []
        for c, i in enumerate(order):
            det = dets[i]
            sign = 1.0 if det.is_right else -1.0
            tr = matched.get(c)
            if tr is None:
                tr = _Track(self._next_id, centres[c], float(sizes[c]), sign * det.score, t)
                self._next_id += 1
                self._tracks.append(tr)
            else:
                tr.vote = (1 - settings.vote_rate) * tr.vote + settings.vote_rate * sign * det.score
                tr.centre, tr.size, tr.last_frame = centres[c], float(sizes[c]), t
            visible.append((i, tr))
        best, best_score = None, -np.inf
        for slots in permutations((0, 1), len(visible)):
            score = sum(tr.vote * SLOT_SIGN[s] + (settings.continuity if tr.slot == s else 0.0)
                        for (_, tr), s in zip(visible, slots))
            if score > best_score + 1e-12:
                best, best_score = slots, score
        for (i, tr), s in zip(visible, best or ()):
            if tr.slot is not None and tr.slot != s:
                self._swaps.append(t)
            tr.slot = s
            det_out[s] = i
            trk_out[s] = tr.ident


def assign_hands(frames: Sequence[Sequence[HandDetection]],
                 settings: TrackerSettings = TrackerSettings()) -> HandAssignment:
    """Give every frame's detections (at most the 2 best per frame are used) left/right slots."""
    tracker = HandTracker(settings)
    det, trk = tracker.update(frames)
    return HandAssignment(det, trk, tracker.swaps)
