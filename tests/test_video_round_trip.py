"""video.round_trip: one frame through a dataset video's codec, in memory (skelpipe/video.py)."""

import numpy as np

from skelpipe.video import VideoWriter, iter_frames, round_trip


def test_round_trip_carries_the_codec_and_equals_a_written_keyframe(tmp_path):
    rng = np.random.default_rng(0)
    frame = np.full((64, 96, 3), 200, np.uint8)
    frame[20:44, 30:60] = (220, 30, 30)                  # a red block
    frame[32, :] = (0, 255, 0)                           # a 1-px green line: chroma is subsampled
    frame = np.clip(frame + rng.normal(0, 3, frame.shape), 0, 255).astype(np.uint8)
    out = round_trip(frame)
    assert out.shape == frame.shape and out.dtype == np.uint8
    assert 0 < np.abs(out.astype(int) - frame).mean() < 8                 # lossy, but close
    assert out[32, :, 1].mean() < 230                                     # the thin line lost saturation
    np.testing.assert_array_equal(round_trip(frame), out)                 # deterministic
    with VideoWriter(tmp_path / "one.mp4", 96, 64, 10) as writer:         # the same as a file's keyframe
        writer.write(frame)
    np.testing.assert_array_equal(next(iter(iter_frames(tmp_path / "one.mp4"))), out)

