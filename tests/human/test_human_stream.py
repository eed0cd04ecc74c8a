"""The streaming lift: a clip within the window is one exact whole-clip fit; a longer one is fitted
in overlapping windows that cover every frame once, match the whole-clip fit, and hold memory
bounded by the window, not the clip."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from human_helpers import INTR, WIDTH, detections_from_truth, two_hand_motion

from skelpipe.human.lift import LiftSettings
from skelpipe.human.stream import FitWindow, StreamingLift, lift_frames
from skelpipe.human.tracks import assign_hands

SIZES = np.array([0.18, 0.18])
SETTINGS = LiftSettings()


def stream(dets, window: FitWindow):
    lifter = StreamingLift(INTR, SIZES, SETTINGS, window)
    batches = [b for d in dets for b in lifter.add(d)] + lifter.finish()
    return lifter, batches


def joined(batches, field):
    return np.concatenate([getattr(b, field) for b in batches])


@pytest.fixture(scope="module")
def long_clip():
    truth = two_hand_motion(300)
    dets = detections_from_truth(truth, INTR, pixel_noise_px=1.0)
    for t in range(40, 46):                      # the left hand lost for a few frames mid-window
        dets[t] = [d for d in dets[t] if d.handedness == "right"]
    return truth, dets


def test_a_clip_within_the_window_is_one_whole_clip_fit(long_clip):
    _, dets = long_clip
    dets = dets[:120]
    lifter, batches = stream(dets, FitWindow(frames=120, context=16))
    a = assign_hands(dets)
    whole = lift_frames(dets, a.detection, a.track, 0, INTR, SIZES, SETTINGS)
    assert lifter.windows == 1 and len(batches) == 1
    assert batches[0].keypoints.tobytes() == whole.keypoints.tobytes()
    assert batches[0].rmse_px.tobytes() == whole.rmse_px.tobytes()


def test_windows_cover_every_frame_once_and_match_the_whole_clip_fit(long_clip):
    truth, dets = long_clip
    lifter, batches = stream(dets, FitWindow(frames=100, context=24))
    assert lifter.windows == 5                                          # 76 + 52 + 52 + 52 + 68 frames
    assert [b.first for b in batches] == list(np.cumsum([0] + [len(b) for b in batches[:-1]]))
    kp = joined(batches, "keypoints")
    assert kp.shape == (300, 2, 21, 4)
    _, whole_batches = stream(dets, FitWindow(frames=1000, context=24))
    whole = joined(whole_batches, "keypoints")
    np.testing.assert_array_equal(kp[..., 3], whole[..., 3])            # the same hands lifted
    valid = whole[..., 3] > 0
    px = np.abs(kp[..., :2] - whole[..., :2])[valid] * WIDTH
    depth = np.abs(kp[..., 2] - whole[..., 2])[valid]
    assert px.max() < 0.05 and depth.max() < 5e-4                        # px, metres
    # and as close to the truth as the whole-clip fit
    err = np.abs(kp[..., 2] - truth[..., 2])[valid]
    err_whole = np.abs(whole[..., 2] - truth[..., 2])[valid]
    assert err.mean() < 1.02 * err_whole.mean()


def test_memory_is_bounded_by_the_window_not_the_clip():
    truth = two_hand_motion(200)
    dets = detections_from_truth(truth, INTR)
    window = FitWindow(frames=100, context=16)

    def peak(frames: int) -> int:
        lifter = StreamingLift(INTR, SIZES, SETTINGS, window)
        tracemalloc.start()
        try:
            for t in range(frames):
                lifter.add(dets[t % 200])
                assert len(lifter._dets) <= window.frames
            lifter.finish()
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    short, long = peak(200), peak(1000)
    assert long < 1.15 * short


def test_window_settings_are_checked():
    with pytest.raises(ValueError, match="context"):
        FitWindow(frames=100, context=25)
