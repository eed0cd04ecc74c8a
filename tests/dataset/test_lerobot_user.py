"""What a LeRobot / HF ``datasets`` user reads from datasets the real stages wrote (issue 12)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq


def _data_table(root):
    return pq.read_table(sorted((root / "data").rglob("*.parquet"))[0])


def test_source_timestamp_is_exact_int64_nanoseconds(stage_datasets):
    root = stage_datasets["robot"]
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["features"]["source_timestamp"]["dtype"] == "int64"
    assert info["features"]["source_timestamp"]["info"]["unit"] == "ns"
    col = _data_table(root).column("source_timestamp")
    assert str(col.type) == "int64"
    stamps = col.to_numpy()
    # epoch-like stamps, one distinct value per frame, about one camera period apart
    assert stamps.min() > 10**18
    assert len(np.unique(stamps)) == len(stamps)
    assert np.all(np.diff(stamps) > 0)
    period = np.median(np.diff(stamps))
    assert 0.5 / info["fps"] * 1e9 < period < 2.0 / info["fps"] * 1e9


def test_keypoint_stats_are_valid_only(stage_datasets):
    """stats.json of observation.keypoints counts u, v, d only where the keypoint is valid."""
    from skelpipe.keypoints import flat_names

    for name in ("robot", "human"):
        root = stage_datasets[name]
        stats = json.loads((root / "meta" / "stats.json").read_text())["observation.keypoints"]
        kp = np.stack(_data_table(root).column("observation.keypoints").to_numpy(zero_copy_only=False))
        kp = kp.reshape(len(kp), 2, 21, 4).astype(np.float64)
        valid = kp[..., 3] > 0.5
        names = flat_names()
        mean, std = np.array(stats["mean"]).reshape(2, 21, 4), np.array(stats["std"]).reshape(2, 21, 4)
        lo, q50 = np.array(stats["min"]).reshape(2, 21, 4), np.array(stats["q50"]).reshape(2, 21, 4)
        assert stats["count"] == [len(kp)] and len(stats["mean"]) == len(names)
        for h in range(2):
            for k in range(21):
                m = valid[:, h, k]
                assert np.isclose(mean[h, k, 3], m.mean())  # the valid flag itself: over every frame
                if m.any():
                    vals = kp[m, h, k, :3]
                    assert np.allclose(mean[h, k, :3], vals.mean(0), atol=1e-6)
                    assert np.allclose(std[h, k, :3], vals.std(0), atol=1e-6)
                    assert np.allclose(lo[h, k, :3], vals.min(0), atol=1e-7)
                    assert np.allclose(q50[h, k, :3], np.quantile(vals, 0.5, axis=0), atol=1e-7)  # exact
                else:  # never seen: the identity normaliser, not std 0
                    assert np.all(mean[h, k, :3] == 0) and np.all(std[h, k, :3] == 1)
        if name == "robot":
            assert valid.mean() > 0.5 and (mean[..., 2][valid.any(0)] > 0.1).all()  # depths, not zeros


def test_gated_vector_stats_never_seen_hand_is_identity():
    from skelpipe.dataset.stats import VectorStats
    from skelpipe.keypoints import validity_gate

    rng = np.random.default_rng(0)
    kp = np.zeros((50, 2, 21, 4))
    kp[:, 1, :, :3] = rng.uniform(0.2, 0.8, (50, 21, 3))
    kp[::2, 1, :, 3] = 1.0  # right hand seen in every other frame; left never
    kp[1::2, 1, :, :3] = 0.0
    s = VectorStats(168, validity_gate())
    s.add_many(kp.reshape(50, -1))
    r = {k: np.array(v).reshape(2, 21, 4) for k, v in s.result().items() if k != "count"}
    assert np.all(r["std"][0, :, :3] == 1) and np.all(r["mean"][0, :, :3] == 0)
    assert np.allclose(r["mean"][1, :, :3], kp[::2, 1, :, :3].mean(0))
    assert np.allclose(r["q10"][1, :, :3], np.quantile(kp[::2, 1, :, :3], 0.1, axis=0))
    assert np.allclose(r["mean"][1, :, 3], 0.5)


def test_hf_datasets_loads_the_frames_through_the_card(stage_datasets, tmp_path, monkeypatch):
    """``datasets.load_dataset(DATASET)`` finds the frame parquet files (not the meta ones) via
    README.md's ``configs:`` block, through the live-pack links, and keeps int64 stamps exact."""
    datasets = __import__("pytest").importorskip("datasets")
    monkeypatch.setenv("HF_DATASETS_CACHE", str(tmp_path / "hf-cache"))
    root = stage_datasets["robot"]
    card = (root / "README.md").read_text()
    assert card.startswith("---\n") and "data_files: data/*/*.parquet" in card
    info = json.loads((root / "meta" / "info.json").read_text())
    ds = datasets.load_dataset(str(root), split="train")
    assert len(ds) == info["total_frames"]
    assert set(ds.column_names) == {k for k, f in info["features"].items() if f["dtype"] != "video"}
    stamps = np.array(ds["source_timestamp"])
    assert stamps.dtype == np.int64 and len(np.unique(stamps)) == len(stamps)
    assert np.array_equal(stamps, _data_table(root).column("source_timestamp").to_numpy())


def test_state_joint_names_are_one_name(stage_datasets):
    root = stage_datasets["robot"]
    info = json.loads((root / "meta" / "info.json").read_text())
    meta = json.loads((root / "meta" / "skelpipe.json").read_text())["episodes"][0]["meta"]
    names = info["features"]["observation.state"]["names"]
    assert meta["state_names"] == names and "left.fr3_joint1" in names
    assert len(meta["state_recorded_names"]) == len(names) and "left_fr3_joint1" in meta["state_recorded_names"]
    assert names.index("left.fr3_joint1") == meta["state_recorded_names"].index("left_fr3_joint1")
