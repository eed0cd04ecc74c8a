"""Synthetic stage work for the executor tests: tiny episodes written through the library API."""

from __future__ import annotations

import hashlib
from pathlib import Path

from skelpipe.dataset import Dataset
from skelpipe.execution import run_jobs
from skelpipe.execution.work import EpisodeJob, StageWork, episode_work
from skelpipe.hashing import identity_key
from skelpipe.synthetic import SyntheticEpisode, synthetic_spec, write_synthetic_episode


def synthetic_jobs(episodes: list[SyntheticEpisode]) -> list[EpisodeJob]:
    return [EpisodeJob(f"ep-{e.seed:02d}", identity_key([str(e.seed)], e.__dict__, "test"), e) for e in episodes]


def synthetic_work(root: Path, episodes: list[SyntheticEpisode]) -> StageWork:
    """The StageWork of a synthetic stage writing ``episodes`` into the dataset ``root`` (created)."""
    ds = Dataset.create_or_open(root, synthetic_spec())
    return episode_work("synthetic", ds.root, synthetic_jobs(episodes), write_synthetic_episode)


def local_pool_dataset(root: Path, episodes: list[SyntheticEpisode], workers: int = 1) -> Dataset:
    """The same episodes through skelpipe's local pool (the reference bytes)."""
    ds = Dataset.create_or_open(root, synthetic_spec())
    with ds.lock():
        run_jobs(ds, synthetic_jobs(episodes), write_synthetic_episode, workers=workers, quiet=True)
        ds.pack()
    return ds


def tree_digest(root: Path) -> dict[str, str]:
    """sha256 of every file of the packed LeRobot layout (meta, data, videos)."""
    out = {}
    for sub in ("meta", "data", "videos"):
        for p in sorted((Path(root) / sub).rglob("*")):
            if p.is_file():
                out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def episode_mtimes(root: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (Path(root) / ".skelpipe" / "episodes").iterdir()}
