"""A dataset written through the library validates and reads back, with our reader and Rerun's."""

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from rerun.experimental import LeRobotReader

from skelpipe.dataset import DatasetReader
from skelpipe.dataset.validate import validate
from skelpipe.synthetic import SyntheticEpisode, synthetic_keypoints, write_synthetic

EPISODES = [SyntheticEpisode(12, 0, "wave"), SyntheticEpisode(9, 1, "clap"), SyntheticEpisode(15, 2, "wave")]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "robot"
    write_synthetic(root, EPISODES)
    return root


def test_validates(dataset):
    assert validate(dataset) == []


def test_layout_follows_lerobot_v3(dataset):
    info = json.loads((dataset / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 30
    assert info["total_episodes"] == 3 and info["total_frames"] == 36 and info["total_tasks"] == 2
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["features"]["observation.keypoints"]["shape"] == [168]
    assert info["features"]["observation.keypoints"]["names"][0] == "left.wrist.u"
    pf = pq.ParquetFile(dataset / "data" / "chunk-000" / "file-000.parquet")
    assert pf.metadata.num_row_groups == 3                      # one row group per episode
    tasks = pd.read_parquet(dataset / "meta" / "tasks.parquet")
    assert tasks.index.name == "task" and tasks.loc["clap", "task_index"] == 1
    eps = pq.read_table(dataset / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [e["videos/observation.images.rgb/from_timestamp"] for e in eps] == [0.0, 12 / 30, 21 / 30]
    assert [e["dataset_from_index"] for e in eps] == [0, 12, 21]
    assert "stats/observation.keypoints/mean" in eps[0]
    stats = json.loads((dataset / "meta" / "stats.json").read_text())
    assert len(stats["observation.keypoints"]["mean"]) == 168
    assert np.array(stats["observation.images.rgb"]["mean"]).shape == (3, 1, 1)


def test_our_reader_returns_values_and_frames(dataset):
    r = DatasetReader(dataset)
    assert r.num_episodes == 3 and r.tasks() == ["wave", "clap"]
    assert np.array_equal(r.keypoints(1), synthetic_keypoints(9, 1))
    frames = list(r.iter_video(2))
    assert len(frames) == 15
    # frame colour encodes (episode seed, frame index): decoded within codec tolerance
    for i, f in enumerate(frames):
        assert abs(int(f[24, 32, 0]) - (8 * i + 80) % 256) <= 3
    assert r.intrinsics(0).width == 64


def test_rerun_lerobot_reader_reads_it(dataset):
    reader = LeRobotReader(dataset)
    assert reader.episodes() == [0, 1, 2]
    for ep, spec in enumerate(EPISODES):
        rows, samples = None, 0
        for chunk in reader.stream(ep).to_chunks():
            if chunk.is_static:
                continue
            batch = chunk.to_record_batch()
            if chunk.entity_path == "/observation.keypoints":
                values = np.array([np.asarray(v.values) for v in batch.column("Scalars:scalars")])
                rows = values
            if chunk.entity_path == "/observation.images.rgb" and "VideoStream:sample" in batch.schema.names:
                samples += chunk.num_rows
        assert rows is not None and rows.shape == (spec.frames, 168)
        expected = synthetic_keypoints(spec.frames, spec.seed).reshape(spec.frames, 168)
        assert np.allclose(rows, expected, atol=1e-7)
        assert samples == spec.frames


def test_av1_dataset_validates_and_reads(tmp_path):
    from dataclasses import replace

    from skelpipe.dataset import Dataset, VideoSettings
    from skelpipe.execution import run_jobs
    from skelpipe.execution.work import EpisodeJob
    from skelpipe.synthetic import synthetic_spec, write_synthetic_episode

    ds = Dataset.create_or_open(tmp_path / "av1", replace(synthetic_spec(), video=VideoSettings.av1()))
    run_jobs(ds, [EpisodeJob(f"e{i}", str(i), SyntheticEpisode(6, i)) for i in range(2)],
             write_synthetic_episode, workers=1, quiet=True)
    ds.pack()
    assert validate(ds.root) == []
    info = json.loads((ds.root / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.rgb"]["info"]["video.codec"] == "av1"
    frames = list(DatasetReader(ds.root).iter_video(1))
    assert len(frames) == 6 and abs(int(frames[3][24, 32, 0]) - (8 * 3 + 40) % 256) <= 6
    assert LeRobotReader(ds.root).episodes() == [0, 1]
