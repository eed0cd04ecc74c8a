"""Build datatrove executors for a stage and run them: one ``PipelineStep`` over the episodes
(``tasks`` ranks), then the pack as a final dependent step.

Completions: datatrove marks a finished rank with ``LOGGING_DIR/completions/<rank>``; skelpipe
knows an episode is finished from its identity key. Before every launch the markers are made to
agree with the episodes: a marker whose rank has an unfinished episode is removed (the rank
runs again and makes only that episode) and a rank whose episodes are all finished gets its
marker (it is never launched). The logging folder is named after the work's digest (stage,
task count, every episode's key and identity), so a changed input or config starts afresh.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
from contextlib import nullcontext
from pathlib import Path
from typing import Any

from ..dataset.work import Dataset, stage_dataset
from ..errors import BadConfig, MissingDependency, SkelpipeError
from ..hashing import canonical_json
from ..progress import echo
from .options import ExecutorOptions
from .pool import default_workers
from .work import JobResult, StageRun, StageWork, load_report, quiet_datatrove

INSTALL_HINT = "install the extra: pip install 'skelpipe[cluster]'"


class StageFailed(SkelpipeError):
    """A rank of the stage failed; the message is its first error (a rerun resumes)."""


def _require(module: str, executor: str) -> None:
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise MissingDependency(None, f"--executor {executor} needs {module}, which is not installed; {INSTALL_HINT}")


_forks_die_with_parent = False


def _forked_children_die_with_parent() -> None:
    """Every process this one forks from now on (datatrove's multiprocess Manager) gets SIGKILL
    when this one dies (``PR_SET_PDEATHSIG``), as skelpipe's pool workers do: a killed run leaves
    nothing behind. Spawned rank processes do it themselves (:func:`run_rank`)."""
    global _forks_die_with_parent
    if _forks_die_with_parent or not sys.platform.startswith("linux"):
        return

    def child() -> None:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG

    os.register_at_fork(after_in_child=child)
    _forks_die_with_parent = True


def work_digest(work: StageWork, tasks: int) -> str:
    """sha256 (16 hex digits) of the stage, the task count and every episode's key and identity."""
    items = [[getattr(it, "key", None), getattr(it, "identity", None)] for it in work.items]
    return hashlib.sha256(canonical_json([work.stage, tasks, items]).encode()).hexdigest()[:16]


def reconcile_completions(work: StageWork, tasks: int, logging_dir: Path, done: list[bool]) -> list[int]:
    """Make datatrove's ``completions/`` agree with the finished episodes (``done``: per item);
    returns the ranks still to run."""
    folder = logging_dir / "completions"
    folder.mkdir(parents=True, exist_ok=True)
    todo = []
    for rank in range(tasks):
        marker = folder / f"{rank:05d}"
        if all(done[i] for i in work.rank_indices(rank, tasks)):
            marker.touch()
        else:
            marker.unlink(missing_ok=True)
            todo.append(rank)
    return todo


def _first_error(errors_dir: Path) -> str | None:
    files = sorted(errors_dir.glob("*.txt")) if errors_dir.is_dir() else []
    return files[0].read_text().strip() if files else None


def _executor(opts: ExecutorOptions, pipeline: list, tasks: int, logging_dir: Path, cpus: int, gpus: int,
              job_name: str, depends: Any = None, quiet: bool = False, mem_per_cpu_gb: float | None = None,
              mem_flag: str = "mem-per-cpu"):
    """The datatrove executor of ``opts.executor`` for ``pipeline`` (``tasks`` ranks), each rank
    with ``cpus`` CPUs of ``mem_per_cpu_gb`` GiB (default ``opts.mem_per_cpu_gb``; ``mem_flag``
    names the option it came from in errors)."""
    mem = opts.mem_per_cpu_gb if mem_per_cpu_gb is None else mem_per_cpu_gb
    if opts.executor == "datatrove":
        from .engines import QuietLocalExecutor

        return QuietLocalExecutor(pipeline, tasks=tasks, workers=opts.workers if tasks > 1 else 1,
                                  logging_dir=str(logging_dir), start_method="spawn", quiet=quiet)
    if opts.executor == "slurm":
        from datatrove.executor import SlurmPipelineExecutor

        bin_dir = Path(sys.executable).parent  # launch_pickled_pipeline and merge_stats live beside python
        env = f"export PATH={bin_dir}:$PATH"
        if os.environ.get("PYTHONPATH"):
            env += f" PYTHONPATH={os.environ['PYTHONPATH']}"
        if mem != int(mem):  # datatrove writes --mem-per-cpu=<n>G
            raise BadConfig(None, f"{mem_flag}: Slurm takes whole GiB here, got {mem:g}")
        return SlurmPipelineExecutor(pipeline, tasks=tasks, time=opts.time, partition=opts.partition,
                                     cpus_per_task=cpus, mem_per_cpu_gb=int(mem), gpus_per_task=gpus,
                                     workers=opts.workers, job_name=job_name, qos=opts.qos or "",
                                     env_command=env, logging_dir=str(logging_dir),
                                     slurm_logs_folder=str(logging_dir / "slurm_logs"), depends=depends)
    from datatrove.executor.ray import RayPipelineExecutor

    return RayPipelineExecutor(pipeline, tasks=tasks, workers=opts.workers, logging_dir=str(logging_dir),
                               cpus_per_task=cpus, mem_per_cpu_gb=mem, gpus_per_task=gpus,
                               ray_remote_kwargs={"resources": dict(opts.ray_resources)} if opts.ray_resources else None)


class _RayCluster:
    """Connect to ``address``, or start a local Ray cluster on the loopback address for this run
    (``num_cpus`` CPUs) and shut it down afterwards. On Linux the local cluster is started by a
    keeper process (:mod:`.ray_local`) that ends all of it, orphans included, when this process
    ends or dies: a killed run leaves no Ray daemon or rank behind."""

    def __init__(self, address: str | None, num_cpus: int):
        self.address, self.num_cpus, self.started = address, num_cpus, False
        self.keeper: subprocess.Popen | None = None

    def __enter__(self) -> _RayCluster:
        if not self.address:  # a local cluster listens on 127.0.0.1 only (Ray's own switch for that)
            os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
        import ray
        import ray._private.ray_constants as ray_constants

        if not self.address:
            ray_constants.ENABLE_RAY_CLUSTER = False
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address, log_to_driver=False)
            else:  # workers import the same skelpipe as this process
                here = str(Path(__file__).resolve().parents[2])
                path = os.pathsep.join(filter(None, (here, os.environ.get("PYTHONPATH"))))
                try:
                    if sys.platform.startswith("linux"):
                        cluster = {"address": self._start_keeper(path)}
                    else:
                        cluster = {"address": "local", "num_cpus": self.num_cpus, "include_dashboard": False}
                    ray.init(**cluster, log_to_driver=False, _node_ip_address="127.0.0.1",
                             runtime_env={"env_vars": {"PYTHONPATH": path}})
                except BaseException:
                    self._stop_keeper()
                    raise
            self.started = True
        return self

    def _start_keeper(self, path: str) -> str:
        """Start the keeper of a local cluster; returns its GCS address."""
        read, write = os.pipe()
        try:
            self.keeper = subprocess.Popen([sys.executable, "-m", "skelpipe.execution.ray_local", str(self.num_cpus),
                                            str(write)], stdin=subprocess.PIPE, pass_fds=(write,),
                                           env=os.environ | {"PYTHONPATH": path}, start_new_session=True)
        finally:
            os.close(write)
        with os.fdopen(read) as fh:
            address = fh.readline().strip()
        if not address:
            code = self.keeper.wait()
            self.keeper = None
            raise SkelpipeError(None, f"could not start a local Ray cluster (exit status {code}; see above)")
        return address

    def _stop_keeper(self) -> None:
        if self.keeper is not None:
            try:
                self.keeper.communicate(b"stop\n", timeout=120)
            except subprocess.TimeoutExpired:  # its session: the keeper and the cluster it started
                os.killpg(self.keeper.pid, signal.SIGKILL)
                self.keeper.wait()
            self.keeper = None

    def __exit__(self, *exc: Any) -> None:
        if self.started:
            import ray

            ray.shutdown()
        self._stop_keeper()


def run_on_executor(work: StageWork, opts: ExecutorOptions, quiet: bool = False) -> StageRun:
    """Run ``work`` on ``opts.executor`` (datatrove, slurm or ray) and pack.

    datatrove and ray wait for the ranks, then run the pack step; a failed rank raises
    :class:`StageFailed` with its first error (finished episodes stay; a rerun resumes); the
    results carry the reports the ranks wrote. slurm submits the ranks as a job array and the
    pack as a job that depends on it (``afterok``), and returns at once (``submitted``).
    """
    _require("datatrove", opts.executor)
    if opts.executor == "ray":
        _require("ray", "ray")
    quiet_datatrove(quiet)
    _forked_children_die_with_parent()
    from .engines import EpisodeStep

    if work.spec is not None:
        with stage_dataset(work.root, work.spec, shared=True):  # create (or check) the dataset
            pass
    ds = Dataset.open(work.root)
    done_before = [work.is_done(ds, it) for it in work.items]
    n = len(work.items)
    tasks = max(1, min(n, opts.tasks or (default_workers() if opts.executor == "datatrove" else n)))
    digest = work_digest(work, tasks)
    logging_dir = Path(opts.logging_dir or Path(work.root) / ".skelpipe" / "executors" / f"{work.stage}-{digest}").absolute()
    errors_dir, reports_dir = logging_dir / "errors", logging_dir / "reports"
    for old in errors_dir.glob("*.txt") if errors_dir.is_dir() else []:
        old.unlink()
    ranks = reconcile_completions(work, tasks, logging_dir / "episodes", done_before)
    job = opts.job_name or f"skelpipe-{work.stage}"
    episodes = _executor(opts, [EpisodeStep(work, opts.cpus_per_task, os.getpid(), str(errors_dir), str(reports_dir),
                                            quiet)], tasks, logging_dir / "episodes", opts.cpus_per_task, work.gpus, job,
                         quiet=quiet)
    pending = tuple(JobResult(it.key, d, {}) for it, d in zip(work.items, done_before))
    if opts.executor == "slurm":
        pack = _pack_executor(opts, work, errors_dir, logging_dir, job, depends=episodes, quiet=quiet)
        pack.skip_completed = False
        shutil.rmtree(logging_dir / "pack" / "completions", ignore_errors=True)
        pack.run()  # submits the episodes array first (its dependency), then the pack job
        ids = (episodes.job_id, pack.job_id)
        echo(f"{work.root}: submitted {len(ranks)} of {tasks} tasks (job {ids[0]}) and the pack (job {ids[1]}, "
             f"afterok); logs in {logging_dir}", quiet)
        return StageRun(pending, submitted=True, logging_dir=logging_dir, ranks_to_run=tuple(ranks), job_ids=ids)
    num_cpus = max(1, (opts.workers if opts.workers > 0 else default_workers()) * opts.cpus_per_task)
    shutil.rmtree(logging_dir / "pack" / "completions", ignore_errors=True)  # the pack always runs (cheap if current)
    with _RayCluster(opts.ray_address, num_cpus) if opts.executor == "ray" else nullcontext():
        for executor in (episodes, _pack_executor(opts, work, errors_dir, logging_dir, job, quiet=quiet)):
            executor.skip_completed = executor is episodes
            _run_checked(executor, errors_dir, logging_dir)
    results = tuple(r if r.skipped else JobResult(r.key, False, load_report(reports_dir, i))
                    for i, r in enumerate(pending))
    return StageRun(results, packed=work.pack, logging_dir=logging_dir, ranks_to_run=tuple(ranks))


def _pack_executor(opts: ExecutorOptions, work: StageWork, errors_dir: Path, logging_dir: Path, job: str,
                   depends: Any = None, quiet: bool = False):
    """The pack step's executor: one task on one CPU with ``opts.pack_memory_gb`` GiB, no GPU."""
    from .engines import PackStep

    return _executor(opts, [PackStep(work, str(errors_dir), quiet)], 1, logging_dir / "pack", 1, 0, f"{job}-pack",
                     depends=depends, quiet=quiet, mem_per_cpu_gb=opts.pack_memory_gb, mem_flag="pack-mem")


def _run_checked(executor: Any, errors_dir: Path, logging_dir: Path) -> None:
    """Run a local or Ray executor; any rank left incomplete becomes one StageFailed line."""
    try:
        executor.run()
    except SkelpipeError:
        raise
    except Exception as exc:  # a rank's error, re-raised by datatrove's pool
        line = _first_error(errors_dir)
        raise StageFailed(None, line or f"a task failed ({exc.__class__.__name__}: {exc}); "
                                        f"logs in {logging_dir}; rerun to resume") from None
    missing = executor.get_incomplete_ranks(skip_completed=True)
    if missing:
        line = _first_error(errors_dir)
        raise StageFailed(None, f"{len(missing)} of {executor.world_size} tasks failed"
                                f"{': ' + line if line else ''}; logs in {logging_dir}; rerun to resume")
