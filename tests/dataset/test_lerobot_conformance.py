"""Optional: lerobot's own loader reads a skelpipe dataset (skips where lerobot is not installed;
it cannot be installed beside this stack, see docs/format.md)."""

import numpy as np
import pytest

from skelpipe.synthetic import SyntheticEpisode, synthetic_keypoints, write_synthetic


@pytest.mark.lerobot
def test_lerobot_dataset_loads_frames_tasks_and_keypoints(tmp_path, monkeypatch):
    datasets = pytest.importorskip("lerobot.datasets.lerobot_dataset")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_DATASETS_CACHE", str(tmp_path / "hf-cache"))
    root = tmp_path / "robot"
    write_synthetic(root, [SyntheticEpisode(8, 0, "wave"), SyntheticEpisode(6, 1, "clap")])
    ds = datasets.LeRobotDataset("skelpipe/synthetic", root=root)
    assert ds.num_episodes == 2 and ds.num_frames == 14
    item = ds[10]                                     # episode 1, frame 2
    assert item["task"] == "clap"
    assert np.allclose(item["observation.keypoints"].numpy(), synthetic_keypoints(6, 1)[2].reshape(-1))
    assert tuple(item["observation.images.rgb"].shape) == (3, 48, 64)
