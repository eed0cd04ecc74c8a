"""Hand identity through a clip: which detection is the left hand and which the right, per frame.

Detections are linked to tracks by image position (Hungarian matching on the wrist/centroid
distance in units of hand size). Each track accumulates a handedness vote (an exponential
average of +score for "right", -score for "left"). Per frame, the visible tracks get distinct
slots (0 = left, 1 = right) maximising ``sum(vote * slot sign) + continuity bonus`` for
keeping last frame's slot, so one frame of label flicker never swaps the hands; only sustained
contrary labels (evidence) do. Pure numpy/scipy, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import permutations
from typing import Sequence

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


def assign_hands(frames: Sequence[Sequence[HandDetection]],
                 settings: TrackerSettings = TrackerSettings()) -> HandAssignment:
    """Give every frame's detections (at most the 2 best per frame are used) left/right slots."""
    from scipy.optimize import linear_sum_assignment  # on first use, like lift.py's scipy

    num = len(frames)
    det_out = np.full((num, 2), -1, dtype=np.int64)
    trk_out = np.full((num, 2), -1, dtype=np.int64)
    tracks: list[_Track] = []
    swaps: list[int] = []
    next_id = 0
    flat = [d for dets in frames for d in dets]
    centres, sizes = centres_and_sizes(np.array([d.pixels for d in flat], float).reshape(-1, 21, 2))
    first = np.concatenate([[0], np.cumsum([len(dets) for dets in frames])])
    for t, dets in enumerate(frames):
        order = sorted(range(len(dets)), key=lambda i: -dets[i].score)[:2]
        geo = [(centres[first[t] + i], float(sizes[first[t] + i])) for i in order]
        live = [tr for tr in tracks if t - tr.last_frame <= settings.max_gap]
        tracks = live
        matched: dict[int, _Track] = {}
        if live and order:
            det_rows = first[t] + np.array(order)
            diff = centres[det_rows][None, :, :] - np.array([tr.centre for tr in live])[:, None, :]   # (live, dets, 2)
            sq = diff * diff
            cost = np.sqrt(sq[..., 0] + sq[..., 1]) / np.maximum(np.array([tr.size for tr in live])[:, None],
                                                                 sizes[det_rows][None, :])
            cost[~np.isfinite(cost)] = 1e9
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols):
                if cost[r, c] <= settings.max_jump * (1 + t - live[r].last_frame):
                    matched[c] = live[r]
        visible: list[tuple[int, _Track]] = []
        for c, i in enumerate(order):
            det = dets[i]
            sign = 1.0 if det.is_right else -1.0
            tr = matched.get(c)
            if tr is None:
                tr = _Track(next_id, geo[c][0], geo[c][1], sign * det.score, t)
                next_id += 1
                tracks.append(tr)
            else:
                tr.vote = (1 - settings.vote_rate) * tr.vote + settings.vote_rate * sign * det.score
                tr.centre, tr.size, tr.last_frame = geo[c][0], geo[c][1], t
            visible.append((i, tr))
        best, best_score = None, -np.inf
        for slots in permutations((0, 1), len(visible)):
            score = sum(tr.vote * SLOT_SIGN[s] + (settings.continuity if tr.slot == s else 0.0)
                        for (_, tr), s in zip(visible, slots))
            if score > best_score + 1e-12:
                best, best_score = slots, score
        for (i, tr), s in zip(visible, best or ()):
            if tr.slot is not None and tr.slot != s:
                swaps.append(t)
            tr.slot = s
            det_out[t, s] = i
            trk_out[t, s] = tr.ident
    return HandAssignment(det_out, trk_out, tuple(sorted(set(swaps))))
