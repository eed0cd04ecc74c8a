"""Where a stage's episodes run: one runner, four executors (``--executor local|datatrove|slurm|ray``).

A per-episode stage (ingest-robot, lift-human, render-overlay, encode) describes its work once
as a :class:`StageWork` and hands it to :func:`run_stage`; it never sees the executor (as
datatrove's ``PipelineStep``\\ s never see ``executor/``). Layout:

    work.py      StageWork, EpisodeJob, JobResult, StageRun; run_items (one share of the items,
                 the same on every executor), run_rank and run_pack (an executor's ranks)
    pool.py      the spawn-based local process pool the items are made in
    local.py     the local executor (the default; also --shard I/N)
    launch.py    datatrove, Slurm and Ray (the ``cluster`` extra; engines.py holds the steps)
    ray_local.py the keeper of a local Ray cluster (ends it when the skelpipe process dies)
    options.py   ExecutorOptions: flags or a YAML file

See docs/scaling.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import BadConfig
from .options import EXECUTORS, ExecutorOptions, load_executor_options, parse_shard

if TYPE_CHECKING:  # work.py pulls in the dataset layer (pyarrow); the CLI imports this package light
    from .work import EpisodeJob, JobResult, StageRun, StageWork


def run_stage(work: StageWork, options: ExecutorOptions | None = None, *, shard: tuple[int, int] | None = None,
              workers: int | None = None, quiet: bool = False) -> StageRun:
    """Run ``work`` on ``options.executor`` (None: ``local``). ``workers``: local processes (the
    other executors take theirs from ``options``); ``shard``: local only (an executor makes its
    own shards)."""
    if options is None or options.executor == "local":
        from .local import run_local

        return run_local(work, workers, quiet, shard)
    if shard is not None:
        raise BadConfig(None, "--shard and --executor: the executor makes the shards; give one of them")
    from .launch import run_on_executor

    return run_on_executor(work, options, quiet)


def run_jobs(ds, jobs: list[EpisodeJob], fn, workers: int | None = None, quiet: bool = False,
             label: str = "episodes", shard: tuple[int, int] | None = None) -> list[JobResult]:
    """The local executor's items for a caller that holds the dataset's lock and packs itself
    (library use: :mod:`skelpipe.dataset`): make every job whose episode is not done, register the
    episode order; returns the results in job order (a shard's only)."""
    from .work import episode_work, run_items

    if shard is None:
        ds.clean_tmp()
    work = episode_work(label, Path(ds.root), jobs, fn)
    results = run_items(work, ds, None if shard is None else work.rank_indices(*shard), workers, quiet)
    work.finish(ds)
    return results


__all__ = ["EXECUTORS", "ExecutorOptions", "load_executor_options", "parse_shard", "run_jobs", "run_stage"]
