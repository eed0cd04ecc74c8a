"""What a stage hands an executor, and what one rank does with it (no datatrove import here).

A stage describes its work once as a :class:`StageWork`: the episodes (items), how to make one,
how to tell one is finished, and what runs once every episode exists (``finish``, then the pack).
Every executor runs the same :func:`run_items` over its share of the items, so the bytes never
depend on the executor: ``local`` runs all of them (or ``--shard I/N``'s) in this machine's
pool; datatrove, Slurm and Ray run one :func:`run_rank` per rank (``items[rank::world_size]``)
and :func:`run_pack` as the final step. A rank writes each made episode's report to
``reports/<item index>.json`` of its logging folder, so the driver shows the same summaries and
warnings as a local run.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..dataset.files import atomic_write_text
from ..dataset.schema import DatasetSpec
from ..dataset.work import Dataset, EpisodeWriter
from ..progress import progress_bar
from .pool import pool_map, worker_start

WorkerFn = Callable[[EpisodeWriter, Any], dict]


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to produce. key: stable episode name; identity: content+config+version hash."""

    key: str
    identity: str
    payload: Any


@dataclass
class JobResult:
    """One item of a run. skipped: finished before this run; report: what the worker returned
    (empty for skipped items and for work still queued on Slurm)."""

    key: str
    skipped: bool
    report: dict


@dataclass(frozen=True)
class StageWork:
    """One per-episode stage, ready for any executor (everything here is picklable).

    stage: its name (``ingest-robot``). root: the dataset folder (on a filesystem every node
    sees). items: one per episode, in dataset order, each with a ``key``. run_item(root, item)
    -> report makes one episode; is_done(ds, item) tells whether it is finished under its
    identity. finish(ds) runs once every item of the run is finished, under the dataset's lock,
    before packing (registers the episode order, declares a new video feature). spec: the
    dataset is created with it when missing (None: it must exist). pack: whether the stage writes
    the dataset and ends by packing it (False: it only reads the dataset and holds the shared
    lock throughout, as ``encode``, which fills caches). initializer: run once in every process
    that makes episodes (e.g. one OpenCV thread). gpus: GPUs each task needs (the Slurm and Ray
    executors request them).
    """

    stage: str
    root: str
    items: tuple[Any, ...]
    run_item: Callable[[str, Any], dict]
    is_done: Callable[[Dataset, Any], bool]
    finish: Callable[[Dataset], None]
    spec: DatasetSpec | None = None
    pack: bool = True
    initializer: Callable[[], None] | None = None
    gpus: int = 0

    def rank_indices(self, rank: int, world_size: int) -> range:
        """Indices into ``items`` of rank ``rank`` of ``world_size`` (also ``--shard rank/world_size``)."""
        return range(rank, len(self.items), world_size)

    def rank_items(self, rank: int, world_size: int) -> tuple[Any, ...]:
        return self.items[rank::world_size]


@dataclass(frozen=True)
class StageRun:
    """What running a StageWork did. results: one per item of this run (a shard's only), in item
    order. packed: whether the live pack changed. submitted: the work is queued (Slurm) and
    ``results`` carry no reports yet. logging_dir, ranks_to_run, job_ids: the executor's logs, the
    ranks it launched (the others were finished), the Slurm jobs (-1: nothing submitted)."""

    results: tuple[JobResult, ...]
    packed: bool = False
    submitted: bool = False
    logging_dir: Path | None = None
    ranks_to_run: tuple[int, ...] = ()
    job_ids: tuple[Any, ...] = field(default_factory=tuple)

    @property
    def made(self) -> int:
        return sum(not r.skipped for r in self.results)


# ---- the episode jobs of ingest-robot and lift-human -------------------------------------------

def run_one_episode(root: str, key: str, identity: str, fn: WorkerFn, payload: Any) -> dict:
    """Make one episode through ``fn(writer, payload)``: written in the work area's tmp folder and
    renamed into place when complete (aborted on any error)."""
    ds = Dataset.open(root)
    writer = ds.writer(key, identity)
    try:
        report = fn(writer, payload) or {}
        writer.commit()
    except BaseException:
        writer.abort()
        raise
    return report


def run_episode_job(root: str, job: EpisodeJob, fn: WorkerFn) -> dict:
    return run_one_episode(root, job.key, job.identity, fn, job.payload)


def episode_job_done(ds: Dataset, job: EpisodeJob) -> bool:
    return ds.is_done(job.key, job.identity)


def register_keys(ds: Dataset, keys: tuple[str, ...]) -> None:
    """The finish of an episode-writing stage: the episode order."""
    ds.register(keys)


def episode_work(stage: str, root: str | Path, jobs: list[EpisodeJob], fn: WorkerFn, spec: DatasetSpec | None = None,
                 gpus: int = 0) -> StageWork:
    """StageWork of a stage that writes whole episodes (ingest-robot, lift-human, synthetic)."""
    return StageWork(stage, str(root), tuple(jobs), functools.partial(run_episode_job, fn=fn), episode_job_done,
                     functools.partial(register_keys, keys=tuple(j.key for j in jobs)), spec=spec, gpus=gpus)


# ---- one share of the items (every executor) ----------------------------------------------------

def run_items(work: StageWork, ds: Dataset, indices: range | None, workers: int | None, quiet: bool = True,
              reports_dir: Path | None = None) -> list[JobResult]:
    """Make the unfinished items ``indices`` (default all) of ``work`` in the local pool
    (``workers`` processes); returns their results in item order. The caller holds the dataset
    lock. ``reports_dir``: also write each made item's report to ``<index>.json`` there."""
    indices = range(len(work.items)) if indices is None else indices
    todo = [i for i in indices if not work.is_done(ds, work.items[i])]
    results = {i: JobResult(work.items[i].key, True, {}) for i in indices}
    with progress_bar(quiet) as bar:
        task = bar.add_task(work.stage, total=len(indices), completed=len(indices) - len(todo))

        def done(n: int, report: dict) -> None:
            i = todo[n]
            results[i] = JobResult(work.items[i].key, False, report or {})
            if reports_dir is not None:
                save_report(reports_dir, i, results[i].report)
            bar.advance(task)

        pool_map(work.run_item, [(work.root, work.items[i]) for i in todo], workers, done,
                 initializer=work.initializer, worker_lock=ds.worker_lock_path)
    return [results[i] for i in indices]


def save_report(reports_dir: Path, index: int, report: dict) -> None:
    Path(reports_dir).mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(reports_dir) / f"{index:07d}.json", json.dumps(report, default=_plain) + "\n")


def load_report(reports_dir: Path, index: int) -> dict:
    path = Path(reports_dir) / f"{index:07d}.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _plain(value: Any) -> Any:
    """numpy scalars and arrays in a report, as JSON numbers and lists."""
    return value.tolist() if hasattr(value, "tolist") else str(value)


def run_rank(work: StageWork, rank: int, world_size: int, episode_workers: int, driver_pid: int,
             reports_dir: str) -> dict[str, int]:
    """Make the unfinished items of rank ``rank``; returns counts {"episodes", "made", "skipped"}.

    It takes the dataset's shared lock (like ``--shard``) and keeps a shared flock on
    ``.skelpipe/workers.lock`` while it lives (so the pack and new runs wait for it).
    ``driver_pid``: the skelpipe process that started the executor; a rank running in a child of
    it (datatrove's local pool) dies with it, and one in the pool of a Ray ``RankWorker`` actor
    with that actor (a Ray worker whose raylet dies exits at once; its forked ranks ran on).
    ``episode_workers``: episodes made at once (the task's CPUs).
    """
    import fcntl

    parent = os.getppid()
    if os.getpid() != driver_pid and (parent == driver_pid or os.environ.get("DATATROVE_EXECUTOR") == "RAY"):
        worker_start(parent, None, None)  # PR_SET_PDEATHSIG: no orphan rank keeps writing
    ds = Dataset.open(work.root)
    with open(ds.worker_lock_path, "a") as worker_lock, ds.lock(shared=True):
        fcntl.flock(worker_lock, fcntl.LOCK_SH)  # released when the rank ends or dies
        if work.initializer is not None:      # the rank's own process makes episodes too
            work.initializer()
        results = run_items(work, ds, work.rank_indices(rank, world_size), episode_workers,
                            reports_dir=Path(reports_dir))
    made = sum(not r.skipped for r in results)
    return {"episodes": len(results), "made": made, "skipped": len(results) - made}


def run_pack(work: StageWork) -> bool:
    """The final step: under the exclusive lock (which waits for every rank's worker lock), clean
    temp debris, ``finish`` and pack (a work that does not pack: ``finish`` under the shared
    lock). Returns whether the live pack changed."""
    ds = Dataset.open(work.root)
    with ds.lock(shared=not work.pack):
        if not work.pack:
            work.finish(ds)
            return False
        ds.clean_tmp()
        work.finish(ds)
        return ds.pack()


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


__all__ = ["EpisodeJob", "JobResult", "StageWork", "StageRun", "episode_work", "run_items", "run_rank", "run_pack",
           "run_one_episode", "load_report"]
