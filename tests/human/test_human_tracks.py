"""Hand identity tracking: no swaps without evidence, swaps with sustained evidence."""

from __future__ import annotations

import numpy as np

from skelpipe.human.estimators.base import HandDetection
from skelpipe.human.tracks import assign_hands


def hand_at(x: float, y: float, label: str, score: float = 0.9) -> HandDetection:
    """A 60-px hand whose keypoints sit around (x, y) px."""
    offsets = np.linspace(-30, 30, 21)
    pixels = np.stack([x + offsets, y + 0.5 * offsets[::-1]], axis=1)
    return HandDetection(pixels, np.zeros((21, 3)) + np.arange(21)[:, None], label, score)


def test_single_frame_label_flicker_never_swaps():
    frames = []
    for t in range(60):
        flicker = t in (10, 11, 30, 45)
        left = hand_at(400 + t, 200, "right" if flicker else "left")
        right = hand_at(150 - t, 210, "left" if flicker else "right")
        frames.append([right, left] if t % 2 else [left, right])
    a = assign_hands(frames)
    assert a.swaps == ()
    for t, dets in enumerate(frames):
        # the detection in the left slot is always the hand on the image right (x ~ 400)
        assert dets[a.detection[t, 0]].pixels[:, 0].mean() > 300
        assert dets[a.detection[t, 1]].pixels[:, 0].mean() < 300
    assert len(set(a.track[:, 0])) == 1 and len(set(a.track[:, 1])) == 1


def test_both_hands_with_the_same_label_get_distinct_slots():
    frames = [[hand_at(100, 200, "right"), hand_at(500, 200, "left")] for _ in range(5)]
    frames += [[hand_at(100, 200, "right"), hand_at(500, 200, "right", 0.6)] for _ in range(5)]
    a = assign_hands(frames)
    assert (a.detection >= 0).all() and a.swaps == ()
    assert (a.detection[:, 1] == 0).all() and (a.detection[:, 0] == 1).all()


def test_hands_crossing_keep_their_identity():
    frames = []
    for t in range(40):
        x_left = 100 + 10 * t   # the left hand moves right across the right hand
        x_right = 500 - 10 * t
        frames.append([hand_at(x_left, 200, "left"), hand_at(x_right, 240, "right")])
    a = assign_hands(frames)
    assert a.swaps == ()
    assert (a.detection[:, 0] == 0).all() and (a.detection[:, 1] == 1).all()


def test_sustained_contrary_labels_are_evidence_for_a_swap():
    frames = [[hand_at(300, 200, "right", 0.55)] for _ in range(2)]
    frames += [[hand_at(300, 200, "left", 0.95)] for _ in range(30)]
    a = assign_hands(frames)
    assert a.detection[0, 1] == 0           # starts in the right slot (its first label)
    assert a.detection[-1, 0] == 0          # ends in the left slot
    assert len(a.swaps) == 1 and 2 < a.swaps[0] < 12


def test_missing_frames_and_more_than_two_detections():
    frames = [[hand_at(100, 100, "left"), hand_at(400, 100, "right"), hand_at(250, 300, "right", 0.2)]]
    frames += [[] for _ in range(3)]
    frames += [[hand_at(110, 100, "left")]]
    a = assign_hands(frames)
    assert a.detection[0].tolist() == [0, 1]    # the weakest of three is dropped
    assert (a.detection[1:4] == -1).all()
    assert a.detection[4].tolist() == [0, -1]
    assert a.track[4, 0] == a.track[0, 0]       # the same track after a 3-frame gap


def test_detections_with_missing_keypoints_are_tracked():
    frames = []
    for t in range(10):
        det = hand_at(200 + 2 * t, 150, "right")
        pixels = det.pixels.copy()
        pixels[t % 21] = np.nan
        frames.append([HandDetection(pixels, det.joints_rel, "right", 0.9)])
    a = assign_hands(frames)
    assert (a.detection[:, 1] == 0).all() and len(set(a.track[:, 1])) == 1
