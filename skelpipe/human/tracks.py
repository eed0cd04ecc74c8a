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
from scipy.optimize import linear_sum_assignment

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


def _centre_and_size(det: HandDetection) -> tuple[np.ndarray, float]:
    px = det.pixels[np.isfinite(det.pixels).all(-1)]
    if len(px) == 0:
        return np.full(2, np.nan), 1.0
    lo, hi = px.min(0), px.max(0)
    wrist = det.pixels[0] if np.isfinite(det.pixels[0]).all() else px.mean(0)
    return 0.5 * (wrist + px.mean(0)), float(max(np.linalg.norm(hi - lo), 1.0))


def assign_hands(frames: Sequence[Sequence[HandDetection]],
                 settings: TrackerSettings = TrackerSettings()) -> HandAssignment:
    """Give every frame's detections (at most the 2 best per frame are used) left/right slots."""
    num = len(frames)
    det_out = np.full((num, 2), -1, dtype=np.int64)
    trk_out = np.full((num, 2), -1, dtype=np.int64)
    tracks: list[_Track] = []
    swaps: list[int] = []
    next_id = 0
    for t, dets in enumerate(frames):
        order = sorted(range(len(dets)), key=lambda i: -dets[i].score)[:2]
        geo = [_centre_and_size(dets[i]) for i in order]
        live = [tr for tr in tracks if t - tr.last_frame <= settings.max_gap]
        tracks = live
        matched: dict[int, _Track] = {}
        if live and order:
            cost = np.array([[np.linalg.norm(g[0] - tr.centre) / max(tr.size, g[1]) for g in geo] for tr in live])
            cost = np.nan_to_num(cost, nan=1e9, posinf=1e9)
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
