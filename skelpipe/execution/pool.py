"""The local process pool every executor makes episodes in: spawn-based workers that die with
their parent, the first user error cancelling what has not started."""

from __future__ import annotations

import functools
import multiprocessing as mp
import os
import signal
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from ..errors import SkelpipeError


def default_workers() -> int:
    """The CPUs this process may run on."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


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
    process pool whose workers die with this
    process (see :func:`worker_start`; ``worker_lock`` is the dataset's worker-lock file).
    ``on_result(i, result)`` is called in the main process as each call finishes. The first user
    error (SkelpipeError) cancels what has not started and is re-raised."""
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


__all__ = ["default_workers", "pool_map", "worker_start"]
