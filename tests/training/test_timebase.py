"""Time, not frames: resampling datasets to the control rate (skelwam_model/data/timebase.py)."""

from __future__ import annotations

import numpy as np
import pytest

from skelpipe.dataset.reader import DatasetReader
from skelpipe.dataset.stats import KeypointStats
from skelwam_model.data.timebase import (
    control_length,
    iter_resampled,
    nearest_frames,
    resample_keypoints,
    resample_linear,
    source_positions,
)
from skelwam_model.modeling.config import ClipConfig
from skelwam_model.presets import load_preset


def test_strides_and_horizons_are_seconds_at_the_control_rate():
    clip = load_preset("paper_real").clip
    assert clip.control_hz == 30 and clip.stride_s == pytest.approx(0.2) and clip.horizon_s == pytest.approx(2.4)


def test_25_fps_maps_to_30_hz_positions_and_nearest_frames():
    assert control_length(26, 25, 30) == 31                       # 1 s of source -> 31 control steps
    assert control_length(26, 30, 30) == 26
    pos = source_positions(7, 25, 30)
    assert np.allclose(pos, np.arange(7) * 25 / 30)
    assert nearest_frames(7, 25, 30, 26).tolist() == [0, 1, 2, 3, 3, 4, 5]   # 2.5 rounds up
    assert nearest_frames(5, 30, 30, 5).tolist() == [0, 1, 2, 3, 4]


def test_linear_keypoints_and_actions_with_masks_preserved():
    kp = np.zeros((3, 2, 21, 4), np.float32)
    kp[:, ..., 0] = np.array([0.0, 1.0, 2.0])[:, None, None]        # u = frame index
    kp[:, ..., 3] = 1.0
    kp[2, 0, 5] = 0.0                                              # hand 0, joint 5 invalid at frame 2
    out = resample_keypoints(kp, np.array([0.0, 0.5, 1.0, 1.5, 2.0]))
    assert np.allclose(out[:, 1, 0, 0], [0, 0.5, 1, 1.5, 2])       # linear in u
    assert out[:, 0, 5, 3].tolist() == [1, 1, 1, 0, 0]             # 1.5 needs frame 2: invalid
    assert not out[3, 0, 5, :3].any() and not out[4, 0, 5].any()   # invalid points are zeros
    actions = np.array([[0.0, 10.0], [1.0, 20.0]])
    assert np.allclose(resample_linear(actions, np.array([0.0, 0.25, 1.0])), [[0, 10], [0.25, 12.5], [1, 20]])


def test_frames_are_streamed_once_with_repeats_and_skips():
    frames = (np.full((2, 2, 3), i, np.uint8) for i in range(6))
    out = [int(f[0, 0, 0]) for f in iter_resampled(frames, np.array([0, 1, 1, 3, 5]))]
    assert out == [0, 1, 1, 3, 5]
    with pytest.raises(ValueError, match="ended"):
        list(iter_resampled(iter([np.zeros(1)]), np.array([0, 2])))


def test_a_25_fps_dataset_is_cut_at_30_hz_in_episodes_and_cache(datasets):
    from skelwam_model.data.cache import DatasetCache
    from skelwam_model.data.clips import load_episodes
    human = datasets["human"]
    reader = DatasetReader(human)
    assert reader.fps == 25
    n = int(reader.episodes[0]["length"])
    stats = KeypointStats((0.5, 0.5, 0.5), (1.0, 1.0, 1.0))
    episodes = load_episodes(human, stats, None, control_hz=30.0)
    assert episodes[0].length == control_length(n, 25, 30) > n
    clip = ClipConfig(image_size=(64, 64))
    length, frames = DatasetCache(human, clip, "tiny:x", "hash").control_frames(0)
    assert length == episodes[0].length and sum(1 for _ in frames) == length
    raw = reader.keypoints(0)
    same = load_episodes(human, stats, None, control_hz=25.0)[0]    # at its own rate: untouched
    assert same.length == n and np.array_equal(same.keypoints[..., 3] > 0, raw[..., 3] > 0.5)


def test_training_says_which_dataset_it_resamples_and_where_stats_come_from(cotrain_run, datasets, tmp_path, capsys):
    from train_configs import cotrain_config

    from skelwam_model.training.train import train
    train(cotrain_config(datasets["robot"], datasets["human"], tmp_path / "r", steps=1, action_steps=1,
                         checkpoint_every=1, quiet=False))
    err = capsys.readouterr().err.replace("\n", "")
    assert f"{datasets['human']}: 25 fps resampled to the 30 Hz control rate" in err
    assert err.count("resampled to the") == 1                     # the 30 fps robot dataset is not
    assert "keypoint statistics computed over 2 dataset(s)" in err   # no --stats: said so
