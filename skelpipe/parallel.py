"""The executor: run per-episode jobs in a local process pool, skipping finished work.

Each job writes one episode through an :class:`~skelpipe.dataset.EpisodeWriter` into the work
area and renames it into place when complete; a job whose episode is already done under the
same identity key is skipped. Output bytes do not depend on the number of workers: episode
order comes from the job list, and every episode is encoded single-threaded.
"""

from __future__ import annotations

import functools
import multiprocessing as mp
import os
import signal
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .dataset.work import Dataset, EpisodeWriter
from .errors import SkelpipeError
from .progress import progress_bar

WorkerFn = Callable[[EpisodeWriter, Any], dict]


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to produce. key: stable episode name; identity: content+config+version hash."""

    key: str
    identity: str
    payload: Any


@dataclass
class JobResult:
    key: str
    skipped: bool
    report: dict


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def run_one_episode(root: str, key: str, identity: str, fn: WorkerFn, payload: Any) -> dict:
    ds = Dataset.open(root)
    writer = ds.writer(key, identity)
    try:
        report = fn(writer, payload) or {}
        writer.commit()
    except BaseException:
        writer.abort()
        raise
    return report


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """``"I/N"`` (0 <= I < N) -> (I, N); None stays None."""
    if text is None:
        return None
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise SkelpipeError(None, f"--shard must look like I/N (e.g. 0/8), got {text!r}") from None
    if not 0 <= i < n:
        raise SkelpipeError(None, f"--shard {text}: need 0 <= I < N")
    return i, n


_PR_SET_PDEATHSIG = 1
_worker_lock_file = None  # kept open for the worker's lifetime (holds its shared flock)


def worker_start(parent_pid: int, worker_lock: str | None, initializer: Callable[[], None] | None) -> None:
    """Pool-worker initializer: die with the parent, mark the dataset as being written, then the
    caller's own initializer.

    On Linux the kernel sends SIGKILL to the worker when its parent dies (``PR_SET_PDEATHSIG``),
    so a killed stage never leaves workers committing episodes; a parent that died before this
    ran is caught by the ``getppid`` check. ``worker_lock``: a file the worker holds a shared
    flock on while it lives, which :class:`~skelpipe.dataset.work.DatasetLock` checks so a new
    run never races with the workers of an old one.
    """
    global _worker_lock_file
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)
    if worker_lock is not None:
        import fcntl

        _worker_lock_file = open(worker_lock, "a")
        fcntl.flock(_worker_lock_file, fcntl.LOCK_SH)
    if initializer is not None:
        initializer()


def pool_map(fn: Callable[..., Any], calls: list[tuple], workers: int | None,
             on_result: Callable[[int, Any], None], initializer: Callable[[], None] | None = None,
             worker_lock: Path | None = None) -> None:
    """Run ``fn(*call)`` for every call: inline for one worker (or one call), else in a spawn-based
    process pool whose workers die with this process (see :func:`worker_start`; ``worker_lock``
    is the dataset's worker-lock file). ``on_result(i, result)`` is called in the main process as
    each call finishes. The first user error (SkelpipeError) cancels what has not started and is
    re-raised."""
    workers = default_workers() if workers is None else max(1, int(workers))
    if workers == 1 or len(calls) <= 1:
        for i, call in enumerate(calls):
            on_result(i, fn(*call))
        return
    error: BaseException | None = None
    start = functools.partial(worker_start, os.getpid(), None if worker_lock is None else str(worker_lock),
                              initializer)
    with ProcessPoolExecutor(max_workers=min(workers, len(calls)), mp_context=mp.get_context("spawn"),
                             initializer=start) as pool:
        futures = {pool.submit(fn, *call): i for i, call in enumerate(calls)}
        for fut in as_completed(futures):
            try:
                on_result(futures[fut], fut.result())
            except SkelpipeError as exc:
                error = error or exc
                for f in futures:
                    f.cancel()
    if error is not None:
        raise error


def run_jobs(ds: Dataset, jobs: list[EpisodeJob], fn: WorkerFn, workers: int | None = None,
             quiet: bool = False, label: str = "episodes",
             shard: tuple[int, int] | None = None) -> list[JobResult]:
    """Run ``fn`` for every job whose episode is not already done; returns results in job order.

    ``shard=(i, n)`` runs only jobs ``i, i+n, i+2n, ...`` (one of n machines sharing the dataset
    folder; run ``skelpipe pack`` once all shards are done). The first user error (SkelpipeError)
    of any job is re-raised after the pool stops; episodes finished before it stay in the work
    area (a rerun resumes from them) but the episode order (``order.json``) only gains the new
    keys once every job succeeded, so a failed run leaves the dataset's files as they were.
    """
    if shard is None:
        ds.clean_tmp()
    all_jobs = jobs
    if shard is not None:
        jobs = jobs[shard[0]::shard[1]]
    todo = [j for j in jobs if not ds.is_done(j.key, j.identity)]
    results = {j.key: JobResult(j.key, True, {}) for j in jobs if j not in todo}
    with progress_bar(quiet) as bar:
        task = bar.add_task(label, total=len(jobs), completed=len(jobs) - len(todo))

        def done(i: int, report: dict) -> None:
            results[todo[i].key] = JobResult(todo[i].key, False, report)
            bar.advance(task)

        pool_map(run_one_episode, [(str(ds.root), j.key, j.identity, fn, j.payload) for j in todo], workers, done,
                 worker_lock=ds.worker_lock_path)
    ds.register(j.key for j in all_jobs)
    return [results[j.key] for j in jobs if j.key in results]
