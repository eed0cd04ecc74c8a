"""Pack streams (issue 23): ``meta/episodes``, data and video files roll over by size as LeRobot v3
writes them, every consumer reads the multi-file dataset, its statistics are those of a one-file
pack of the same episodes, and the pack's memory does not grow with the number of episodes."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import tracemalloc
from importlib import import_module
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from skelpipe.dataset import OVERLAY_FEATURE, RGB_FEATURE, Dataset, DatasetReader
from skelpipe.dataset.validate import validate
from skelpipe.synthetic import SyntheticEpisode, synthetic_keypoints, write_copies, write_synthetic

pack_module = import_module("skelpipe.dataset.pack")  # the module
EPISODES = [SyntheticEpisode(2 + i % 5, i, ("wave", "clap", "point")[i % 3]) for i in range(24)]
#: small limits, so that 24 episodes of a few frames make several files of each kind and chunks
EPISODES_FILE_MB = 0.04   # about 3 rows of ~14 KB of statistics each
DATA_FILE_MB = 0.012      # about 2 episodes
VIDEO_FILE_MB = 0.004     # about 2 episodes' rgb, 3 of the overlay
CHUNK_FILES = 3


def _overlay(length: int, seed: int) -> list[np.ndarray]:
    """Grey frames whose level encodes (seed, frame index)."""
    return [np.full((48, 64, 3), (40 * seed + 20 * i) % 200 + 20, np.uint8) for i in range(length)]


def _digest(root: Path) -> dict[str, str]:
    cur = (root / ".skelpipe" / "current").resolve()
    return {str(p.relative_to(cur)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(cur.rglob("*")) if p.is_file()}


def _repack(src: Path, dst: Path, **kw) -> Path:
    """A copy of ``src``'s work area, packed anew (its live pack dropped) with ``pack(**kw)``."""
    shutil.copytree(src, dst, symlinks=True)
    (dst / ".skelpipe" / "current").unlink()
    shutil.rmtree(dst / ".skelpipe" / "packs")
    assert Dataset.open(dst).pack(**kw)
    return dst


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    """(multi-file pack, one-file pack) of the same 24 episodes with an added overlay video."""
    base = tmp_path_factory.mktemp("streams")
    ds = write_synthetic(base / "one", EPISODES)
    ds.add_video_feature(OVERLAY_FEATURE)
    for key, ep in zip(ds.order(), EPISODES):
        ds.add_video(key, OVERLAY_FEATURE, _overlay(ep.frames, ep.seed), f"overlay-{key}", meta={"overlay": {"n": ep.seed}})
    assert ds.pack()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pack_module, "DATA_FILES_SIZE_IN_MB", DATA_FILE_MB)
        mp.setattr(pack_module, "VIDEO_FILES_SIZE_IN_MB", VIDEO_FILE_MB)
        mp.setattr(pack_module, "CHUNKS_SIZE", CHUNK_FILES)
        multi = _repack(base / "one", base / "multi", episodes_file_mb=EPISODES_FILE_MB)
        again = _repack(base / "one", base / "again", episodes_file_mb=EPISODES_FILE_MB)
    return multi, base / "one", again


def _files(root: Path, pattern: str) -> list[Path]:
    return sorted((root / ".skelpipe" / "current").resolve().glob(pattern))


def test_every_kind_of_file_rolls_over_into_several_files_and_chunks(packed):
    multi, one, _ = packed
    episodes = _files(multi, "meta/episodes/*/*.parquet")
    assert len(episodes) >= 6 and {p.parent.name for p in episodes} >= {"chunk-000", "chunk-001"}
    assert len(_files(multi, "data/*/*.parquet")) >= 6
    for key in (RGB_FEATURE, OVERLAY_FEATURE):
        assert len(_files(multi, f"videos/{key}/*/*.mp4")) >= 4
    assert all(len(_files(one, p)) == 1 for p in ("meta/episodes/*/*.parquet", "data/*/*.parquet",
                                                   f"videos/{RGB_FEATURE}/*/*.mp4"))


def test_multi_file_dataset_validates_and_reads_back(packed):
    multi, _, _ = packed
    assert validate(multi) == []
    r = DatasetReader(multi)
    assert r.num_episodes == len(EPISODES) and r.tasks() == ["wave", "clap", "point"]
    for i, ep in enumerate(EPISODES):
        assert np.array_equal(r.keypoints(i), synthetic_keypoints(ep.frames, ep.seed))
        rgb = list(r.iter_video(i, RGB_FEATURE))
        overlay = list(r.iter_video(i, OVERLAY_FEATURE))
        assert len(rgb) == len(overlay) == ep.frames
        for t in range(ep.frames):  # the frame colours encode (seed, frame index): the right frames
            assert abs(int(rgb[t][24, 32, 0]) - (8 * t + 40 * ep.seed) % 256) <= 3
            assert abs(int(overlay[t][24, 32, 1]) - int(_overlay(ep.frames, ep.seed)[t][0, 0, 1])) <= 3
        assert r.episode_meta(i)["overlay"] == {"n": ep.seed}


def test_meta_files_are_consistent_with_the_data_and_video_files(packed):
    multi, _, _ = packed
    cur = (multi / ".skelpipe" / "current").resolve()
    rows = []
    for path in _files(multi, "meta/episodes/*/*.parquet"):  # path order = what lerobot concatenates
        these = pq.read_table(path).to_pylist()
        where = (int(path.parent.name[6:]), int(path.stem[5:]))
        assert all((r["meta/episodes/chunk_index"], r["meta/episodes/file_index"]) == where for r in these)
        rows += these
    assert [r["episode_index"] for r in rows] == list(range(len(EPISODES)))
    assert [r["length"] for r in rows] == [ep.frames for ep in EPISODES]
    assert [r["tasks"] for r in rows] == [[ep.task] for ep in EPISODES]
    start = 0
    for r in rows:  # each episode's frames are where its row says, with its global indices
        data = cur / f"data/chunk-{r['data/chunk_index']:03d}/file-{r['data/file_index']:03d}.parquet"
        t = pq.read_table(data, filters=[("episode_index", "=", r["episode_index"])])
        assert t.num_rows == r["length"] and (r["dataset_from_index"], r["dataset_to_index"]) == (start, start + r["length"])
        assert t.column("index").to_pylist() == list(range(start, start + r["length"]))
        start += r["length"]
    for key in (RGB_FEATURE, OVERLAY_FEATURE):  # an episode's window starts after the frames before it in its file
        before: dict[tuple[int, int], int] = {}
        for r in rows:
            where = (r[f"videos/{key}/chunk_index"], r[f"videos/{key}/file_index"])
            frames = before.get(where, 0)
            assert r[f"videos/{key}/from_timestamp"] == frames / 30
            assert r[f"videos/{key}/to_timestamp"] == (frames + r["length"]) / 30
            before[where] = frames + r["length"]
        for (chunk, file), frames in before.items():
            with __import__("av").open(str(cur / f"videos/{key}/chunk-{chunk:03d}/file-{file:03d}.mp4")) as c:
                assert sum(1 for p in c.demux(c.streams.video[0]) if p.pts is not None) == frames
    data_files = {(r["data/chunk_index"], r["data/file_index"]) for r in rows}
    video_files = {(r[f"videos/{RGB_FEATURE}/chunk_index"], r[f"videos/{RGB_FEATURE}/file_index"]) for r in rows}
    assert len(data_files) != len(video_files)   # the kinds roll over independently


def test_multi_file_pack_holds_what_a_one_file_pack_holds(packed):
    """Same rows, frames and metadata; the statistics aggregated file by file equal those of one
    aggregation over all episodes up to float64 rounding (the keypoints' are pooled: exact)."""
    multi, one, _ = packed

    def rows(root):
        out = []
        for path in _files(root, "meta/episodes/*/*.parquet"):
            out += pq.read_table(path).to_pylist()
        return [{k: v for k, v in r.items() if not k.startswith(("data/", "videos/", "meta/"))} for r in out]

    assert rows(multi) == rows(one)   # per-episode statistics, indices, tasks: exact
    frames = [pa.concat_tables(pq.read_table(p) for p in _files(root, "data/*/*.parquet")) for root in (multi, one)]
    assert frames[0].equals(frames[1])
    for name in ("tasks.parquet", "info.json"):
        a, b = ((root / "meta" / name).read_bytes() for root in (multi, one))
        assert a == b or name == "info.json"   # info.json names the (monkeypatched) file sizes
    meta = [json.loads((root / "meta" / "skelpipe.json").read_text()) for root in (multi, one)]
    assert meta[0]["episodes"] == meta[1]["episodes"] and len(meta[0]["episodes"]) == len(EPISODES)
    assert meta[0]["keypoint_stats"]["count"] == meta[1]["keypoint_stats"]["count"]
    assert np.allclose(meta[0]["keypoint_stats"]["mean"], meta[1]["keypoint_stats"]["mean"], rtol=1e-12, atol=0)
    assert np.allclose(meta[0]["keypoint_stats"]["std"], meta[1]["keypoint_stats"]["std"], rtol=1e-9, atol=0)
    stats = [json.loads((root / "meta" / "stats.json").read_text()) for root in (multi, one)]
    assert list(stats[0]) == list(stats[1])
    for feature, values in stats[1].items():
        assert list(stats[0][feature]) == list(values)
        for stat, v in values.items():
            got = stats[0][feature][stat]
            if stat in ("min", "max", "count") or feature == "observation.keypoints":
                assert got == v, (feature, stat)
            else:
                assert np.allclose(got, v, rtol=1e-9, atol=1e-12), (feature, stat)


def test_a_repack_writes_the_same_bytes(packed):
    multi, _, again = packed
    assert _digest(multi) == _digest(again)


def test_hf_datasets_loads_every_episodes_file_as_lerobot_does(packed):
    """lerobot 0.4's ``load_nested_dataset``: ``Dataset.from_parquet`` of every
    ``meta/episodes/*/*.parquet`` in path order; row i is episode i."""
    datasets = pytest.importorskip("datasets")
    multi, _, _ = packed
    files = [str(p) for p in sorted((multi / "meta" / "episodes").glob("*/*.parquet"))]
    eps = datasets.Dataset.from_parquet(files, cache_dir=str(multi.parent / "hf-cache"))
    assert eps["episode_index"] == list(range(len(EPISODES)))
    assert eps[len(EPISODES) - 1]["dataset_to_index"] == sum(ep.frames for ep in EPISODES)


def test_rerun_reads_every_episode(packed):
    from rerun.experimental import LeRobotReader

    multi, _, _ = packed
    assert LeRobotReader(multi).episodes() == list(range(len(EPISODES)))


@pytest.mark.lerobot
def test_lerobot_loads_the_multi_file_dataset(packed, monkeypatch):
    datasets = pytest.importorskip("lerobot.datasets.lerobot_dataset")
    multi, _, _ = packed
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    ds = datasets.LeRobotDataset("skelpipe/multi", root=multi)
    assert ds.num_episodes == len(EPISODES) and ds.num_frames == sum(ep.frames for ep in EPISODES)
    last = len(EPISODES) - 1
    item = ds[ds.num_frames - 1]                                       # the last frame of the last file
    assert item["task"] == EPISODES[last].task and int(item["episode_index"]) == last
    assert np.allclose(item["observation.keypoints"].numpy(),
                       synthetic_keypoints(EPISODES[last].frames, EPISODES[last].seed)[-1].reshape(-1))


def _pack_memory_kib(root: Path, count: int) -> tuple[float, float]:
    """(peak, held after the last episode) KiB of Python allocations (numpy's buffers included:
    tracemalloc) while packing ``count`` copies of a 20-frame episode."""
    ds = write_copies(root, count, frames=20)
    held = []

    def progress(phase: str, done: int, total: int) -> None:
        if phase == "pack: write" and done == total:
            held.append(tracemalloc.get_traced_memory()[0] / 1024)

    tracemalloc.start()
    try:
        ds.pack(progress, episodes_file_mb=0.25)
        return tracemalloc.get_traced_memory()[1] / 1024, held[0]
    finally:
        tracemalloc.stop()


def test_pack_memory_does_not_grow_with_the_episode_count(tmp_path):
    """Packing 300 instead of 150 episodes (of 20 frames: past the 2,048 frames the pooled keypoint
    quantiles sample, at the same point of their subsampling) takes no more memory, at its peak or
    held at the end of the pass, than the episode keys (~0.3 KiB each). Holding each episode's
    parsed record, as the pack did before, would add ~50 KiB per episode to what is held."""
    small = _pack_memory_kib(tmp_path / "small", 150)
    large = _pack_memory_kib(tmp_path / "large", 300)
    assert validate(tmp_path / "large") == [] and DatasetReader(tmp_path / "large").num_episodes == 300
    assert (large[0] - small[0]) / 150 < 1.0, (small, large)
    assert (large[1] - small[1]) / 150 < 1.0, (small, large)


def test_pack_shows_progress_unless_quiet(tmp_path):
    root = tmp_path / "d"
    write_synthetic(root, EPISODES[:3])
    (root / ".skelpipe" / "current").unlink()           # so that the pack has work to do
    loud = subprocess.run([sys.executable, "-m", "skelpipe.cli", "pack", str(root)], capture_output=True, text=True)
    assert loud.returncode == 0 and "pack: check" in loud.stderr and "pack: write" in loud.stderr
    assert "3/3" in loud.stderr and "packed" in loud.stderr
    quiet = subprocess.run([sys.executable, "-m", "skelpipe.cli", "pack", str(root), "-q"], capture_output=True, text=True)
    assert quiet.returncode == 0 and quiet.stderr == ""
    calls = []
    (root / ".skelpipe" / "current").unlink()
    Dataset.open(root).pack(lambda phase, done, total: calls.append((phase, done, total)))
    assert calls[-1] == ("pack: write", 3, 3) and ("pack: check", 3, 3) in calls
