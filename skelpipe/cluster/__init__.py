"""Scale-out on datatrove's executors: ``--executor local|datatrove|slurm|ray``.

A per-episode stage hands a :class:`StageWork` (its episodes, how to make one, how to tell
one is done) to :func:`run_stage`, which runs one datatrove ``PipelineStep`` per stage (each
rank a list of episodes) and the pack as a final dependent step. ``local`` (the default) never
comes here: it is the process pool of :mod:`skelpipe.parallel` and needs no extra. See
docs/scaling.md.
"""

from .options import EXECUTORS, ExecutorOptions, load_executor_options
from .work import StageWork

__all__ = ["EXECUTORS", "ExecutorOptions", "StageWork", "load_executor_options", "run_episode_jobs", "run_stage"]


def run_episode_jobs(stage: str, ds, jobs: list, fn, options: ExecutorOptions, quiet: bool = False,
                     gpus: int = 0) -> list:
    """Run the :class:`~skelpipe.parallel.EpisodeJob` list of ingest-robot / lift-human on an
    executor; returns one JobResult per job (``skipped``: finished before this run; reports of
    the made episodes are in the executor's logs)."""
    from ..parallel import JobResult
    from .work import episode_work

    done = [ds.is_done(j.key, j.identity) for j in jobs]
    run_stage(episode_work(stage, ds, jobs, fn, gpus), options, quiet)
    return [JobResult(j.key, d, {}) for j, d in zip(jobs, done)]


def run_stage(work: StageWork, options: ExecutorOptions, quiet: bool = False):
    """Run ``work`` on the executor ``options.executor`` (not ``local``); see :mod:`.launch`."""
    from .launch import run_stage as _run

    return _run(work, options, quiet)
