"""What a stage hands an executor, and what one rank does with it (no datatrove import here).

A rank is the list ``items[rank::world_size]`` of a stage's episodes. It takes the dataset's
shared lock (like ``--shard``), keeps a shared flock on ``.skelpipe/workers.lock`` while it
lives (so ``skelpipe pack`` and new runs wait for it), dies with the process that started it
when that is skelpipe's own process (local ranks), skips every episode whose identity key says
it is finished, and makes the rest through the same worker functions as the local pool, so the
bytes are the same.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..dataset.work import Dataset
from ..parallel import EpisodeJob, pool_map, run_one_episode, worker_start


@dataclass(frozen=True)
class StageWork:
    """One per-episode stage, ready for an executor (everything here is picklable).

    stage: its name (``ingest-robot``). root: the dataset folder (on a filesystem every node
    sees). items: one per episode, in dataset order. run_item(root, item) -> report makes one
    episode (items have ``key`` and ``identity``); is_done(ds, item) tells whether it is finished
    under its identity key. finish(ds) runs in the pack step, under the exclusive lock, before
    packing (registers the episode order, declares a new video feature). initializer: run once in every process that makes
    episodes (e.g. one OpenCV thread). gpus: GPUs each task needs (0 for CPU-only stages; the
    Slurm and Ray executors request them).
    """

    stage: str
    root: str
    items: tuple[Any, ...]
    run_item: Callable[[str, Any], dict]
    is_done: Callable[[Dataset, Any], bool]
    finish: Callable[[Dataset], None]
    initializer: Callable[[], None] | None = None
    gpus: int = 0

    def rank_items(self, rank: int, world_size: int) -> tuple[Any, ...]:
        return self.items[rank::world_size]


# ---- the episode jobs of ingest-robot and lift-human -------------------------------------------

def run_episode_job(root: str, job: EpisodeJob, fn: Callable) -> dict:
    """Make one episode through ``fn(writer, payload)`` (as :func:`skelpipe.parallel.run_jobs`)."""
    return run_one_episode(root, job.key, job.identity, fn, job.payload)


def episode_job_done(ds: Dataset, job: EpisodeJob) -> bool:
    return ds.is_done(job.key, job.identity)


def register_keys(ds: Dataset, keys: tuple[str, ...]) -> None:
    """The pack step's finish for ingest-robot / lift-human: the episode order, once every rank succeeded."""
    ds.register(keys)


def episode_work(stage: str, ds: Dataset, jobs: list[EpisodeJob], fn: Callable, gpus: int = 0) -> StageWork:
    """StageWork of a stage built on :class:`EpisodeJob` (ingest-robot, lift-human)."""
    return StageWork(stage, str(ds.root), tuple(jobs), functools.partial(run_episode_job, fn=fn), episode_job_done,
                     functools.partial(register_keys, keys=tuple(j.key for j in jobs)), gpus=gpus)


# ---- one rank --------------------------------------------------------------------------------

def run_rank(work: StageWork, rank: int, world_size: int, episode_workers: int, driver_pid: int) -> dict[str, int]:
    """Make the unfinished episodes of rank ``rank``; returns counts {"episodes", "made", "skipped"}.

    ``driver_pid``: the skelpipe process that started the executor; a rank running in a child of
    it (datatrove's local pool) dies with it. ``episode_workers``: episodes made at once (the
    task's CPUs), in skelpipe's own spawn pool whose workers die with the rank.
    """
    import fcntl

    if os.getpid() != driver_pid and os.getppid() == driver_pid:
        worker_start(driver_pid, None, None)  # PR_SET_PDEATHSIG: no orphan rank keeps writing
    ds = Dataset.open(work.root)
    items = work.rank_items(rank, world_size)
    with open(ds.worker_lock_path, "a") as worker_lock, ds.lock(shared=True):
        fcntl.flock(worker_lock, fcntl.LOCK_SH)  # released when the rank ends or dies
        todo = [it for it in items if not work.is_done(ds, it)]
        if work.initializer is not None and (episode_workers == 1 or len(todo) <= 1):
            work.initializer()
        pool_map(work.run_item, [(work.root, it) for it in todo], episode_workers, lambda i, r: None,
                 initializer=work.initializer, worker_lock=ds.worker_lock_path)
    return {"episodes": len(items), "made": len(todo), "skipped": len(items) - len(todo)}


def run_pack(work: StageWork) -> bool:
    """The final step: under the exclusive lock (which waits for every rank's worker lock), clean
    temp debris, ``finish`` and pack. Returns whether the live pack changed."""
    ds = Dataset.open(work.root)
    with ds.lock():
        ds.clean_tmp()
        work.finish(ds)
        return ds.pack()


__all__ = ["StageWork", "episode_work", "run_pack", "run_rank"]


def quiet_datatrove(quiet: bool) -> None:
    """Silence datatrove's loguru logs when quiet (each rank calls it in its own process)."""
    if quiet:
        from loguru import logger

        logger.disable("datatrove")


def record_error(errors_dir: str, rank: Any, line: str) -> None:
    """A rank's one-line error, for the driver to re-raise (``ERRORS_DIR/<rank>.txt``)."""
    path = Path(errors_dir)
    path.mkdir(parents=True, exist_ok=True)
    (path / f"{rank}.txt").write_text(line + "\n")
