"""A failing command leaves every byte of an existing dataset as it was; pack refuses to publish
a dataset with an episode it cannot read (issue 12, "Loses data or memory")."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq

from skelpipe.dataset import Dataset, DatasetReader
from skelpipe.dataset.validate import validate
from skelpipe.execution import run_jobs
from skelpipe.execution.work import EpisodeJob
from skelpipe.hashing import identity_key
from skelpipe.robot.synth import SynthSpec, write_synthetic_bag
from skelpipe.synthetic import SyntheticEpisode, write_synthetic, write_synthetic_episode

from .helpers import assert_one_line_exit_2, skelpipe, small_robot_dataset, snapshot


def test_failed_ingest_does_not_register_its_episode(tmp_path):
    root, _ = small_robot_dataset(tmp_path)
    nan_bag = write_synthetic_bag(tmp_path / "nan_bag", SynthSpec(duration_s=1.0, nan_frames=((-5.0, 5.0),))).path
    before = snapshot(root)
    proc = skelpipe("ingest-robot", nan_bag, "-e", "fr3_xhand", "-o", root, "-q", "-j", "1")
    assert_one_line_exit_2(proc, str(nan_bag))
    assert snapshot(root) == before
    assert Dataset.open(root).order() == ["robot_bag"]


def _corrupt(path: Path) -> None:
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid - 64:mid + 64] = b"\xff" * 128
    path.write_bytes(bytes(data[: len(data) - 16]))


def test_render_overlay_on_corrupt_parquet_changes_nothing(tmp_path):
    root, _ = small_robot_dataset(tmp_path)
    _corrupt(root / ".skelpipe" / "episodes" / "robot_bag" / "frames.parquet")
    before = snapshot(root)
    proc = skelpipe("render-overlay", root, "-q", "-j", "1")
    assert_one_line_exit_2(proc, "frames.parquet", "unreadable")
    assert snapshot(root) == before


def _dataset_with_unpacked_episodes(root: Path) -> Dataset:
    """A packed synthetic dataset of 2 episodes plus 2 finished but not yet packed ones."""
    write_synthetic(root, [SyntheticEpisode(12, i) for i in range(2)])
    ds = Dataset.open(root)
    more = [SyntheticEpisode(12, i) for i in range(2, 4)]
    run_jobs(ds, [EpisodeJob(f"synthetic-{e.seed:03d}", identity_key([str(e.seed)], e.__dict__, "synthetic"), e)
                  for e in more], write_synthetic_episode, workers=1, quiet=True)
    return ds


def _live_episodes(root: Path) -> int:
    return DatasetReader(root).num_episodes


def test_pack_refuses_an_unreadable_episode_json(tmp_path):
    root = tmp_path / "d"
    ds = _dataset_with_unpacked_episodes(root)
    (ds.episode_dir("synthetic-003") / "episode.json").write_text('{"key": "synthetic-003", "ident')
    before = snapshot(root)
    assert_one_line_exit_2(skelpipe("pack", root), "synthetic-003/episode.json", "refusing to pack")
    assert snapshot(root) == before and _live_episodes(root) == 2 and validate(root) == []


def test_pack_refuses_when_every_episode_json_is_unreadable(tmp_path):
    root = tmp_path / "d"
    ds = _dataset_with_unpacked_episodes(root)
    for key in ds.order():
        (ds.episode_dir(key) / "episode.json").write_bytes(b"\x00" * 10)
    before = snapshot(root)
    assert_one_line_exit_2(skelpipe("pack", root), "episode.json")
    assert snapshot(root) == before and _live_episodes(root) == 2


def test_pack_refuses_a_corrupt_episode_parquet(tmp_path):
    root = tmp_path / "d"
    ds = _dataset_with_unpacked_episodes(root)
    _corrupt(ds.episode_dir("synthetic-002") / "frames.parquet")
    before = snapshot(root)
    assert_one_line_exit_2(skelpipe("pack", root), "synthetic-002/frames.parquet")
    assert snapshot(root) == before and _live_episodes(root) == 2


def test_pack_refuses_a_truncated_episode_video(tmp_path):
    root = tmp_path / "d"
    ds = _dataset_with_unpacked_episodes(root)
    video = ds.episode_dir("synthetic-003") / "observation.images.rgb.mp4"
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    before = snapshot(root)
    assert_one_line_exit_2(skelpipe("pack", root), "synthetic-003")
    assert snapshot(root) == before and _live_episodes(root) == 2
    # the episodes that are fine were not touched and still pack once the broken one is redone
    assert pq.read_table(ds.episode_dir("synthetic-002") / "frames.parquet").num_rows == 12
