"""datatrove's LocalPipelineExecutor and a local Ray cluster, started by the tests: the same bytes
as skelpipe's local pool for any executor, task and worker count; reruns do no work; a killed
run (datatrove; the driver of a local Ray cluster) leaves no process behind and, rerun, finishes
the dataset; a GPU estimator gets a GPU on Slurm and Ray for its stage only."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from skelpipe.errors import BadConfig, MissingDependency
from skelpipe.execution import ExecutorOptions, run_stage
from skelpipe.execution.options import load_executor_options
from skelpipe.synthetic import SyntheticEpisode

from .helpers import episode_mtimes, local_pool_dataset, synthetic_work, tree_digest

pytest.importorskip("datatrove", reason="the 'cluster' extra is not installed")

EPISODES = [SyntheticEpisode(6 + i, i) for i in range(5)]
HERE = Path(__file__).resolve().parent


def _ray_processes(since: float) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(["name", "create_time"]):
        if p.info["name"] in ("raylet", "gcs_server") and p.info["create_time"] >= since - 1:
            out.append(p)
    return out


@pytest.mark.parametrize("kind,tasks,workers", [("datatrove", 3, 2), ("datatrove", 2, 1), ("ray", 2, 2)])
def test_executor_gives_the_local_pool_bytes_and_a_rerun_does_no_work(tmp_path, kind, tasks, workers):
    if kind == "ray":
        pytest.importorskip("ray", reason="the 'cluster' extra is not installed")
    started = time.time()
    ref = local_pool_dataset(tmp_path / "ref", EPISODES)
    opts = ExecutorOptions(executor=kind, tasks=tasks, workers=workers)
    first = run_stage(synthetic_work(tmp_path / kind, EPISODES), opts, quiet=True)
    assert first.ranks_to_run == tuple(range(tasks))
    # every made episode's report comes back from its rank, in episode order
    assert [(r.key, r.skipped, r.report) for r in first.results] == [
        (f"ep-{e.seed:02d}", False, {"frames": e.frames}) for e in EPISODES]
    assert tree_digest(tmp_path / kind) == tree_digest(ref.root) and len(tree_digest(ref.root)) >= 7
    completions = sorted(p.name for p in (first.logging_dir / "episodes" / "completions").iterdir())
    assert completions == [f"{r:05d}" for r in range(tasks)]          # datatrove agrees with our keys
    before = episode_mtimes(tmp_path / kind)
    again = run_stage(synthetic_work(tmp_path / kind, EPISODES), opts, quiet=True)
    assert again.ranks_to_run == () and episode_mtimes(tmp_path / kind) == before
    assert all(r.skipped and r.report == {} for r in again.results)
    assert tree_digest(tmp_path / kind) == tree_digest(ref.root)
    if kind == "ray":
        assert _ray_processes(started) == []                          # the local cluster was shut down


def test_a_deleted_episode_reopens_its_rank_only(tmp_path):
    """Completions follow the identity keys: a rank whose episode went missing runs again."""
    import shutil

    opts = ExecutorOptions(executor="datatrove", tasks=2, workers=1)
    run_stage(synthetic_work(tmp_path / "d", EPISODES), opts, quiet=True)
    shutil.rmtree(tmp_path / "d" / ".skelpipe" / "episodes" / "ep-03")   # rank 1 (episodes 1, 3)
    before = episode_mtimes(tmp_path / "d")
    again = run_stage(synthetic_work(tmp_path / "d", EPISODES), opts, quiet=True)
    after = episode_mtimes(tmp_path / "d")
    assert again.ranks_to_run == (1,)
    assert {k for k in after if after[k] != before.get(k)} == {"ep-03"}
    assert tree_digest(tmp_path / "d") == tree_digest(local_pool_dataset(tmp_path / "ref", EPISODES).root)


def test_a_failing_episode_is_one_error_line_and_keeps_what_finished(tmp_path):
    from skelpipe.dataset import Dataset
    from skelpipe.errors import SkelpipeError

    bad = EPISODES[:3] + [SyntheticEpisode(0, 7)]                # 0 frames: "no usable frames"
    with pytest.raises(SkelpipeError, match="synthetic:7: no usable frames") as err:
        run_stage(synthetic_work(tmp_path / "d", bad), ExecutorOptions(executor="datatrove", tasks=2, workers=2), quiet=True)
    assert "\n" not in err.value.one_line()
    ds = Dataset.open(tmp_path / "d")
    assert ds.order() == [] and not (tmp_path / "d" / "meta").exists()   # no pack, no order from a failed run
    assert {p.name for p in ds.work.joinpath("episodes").iterdir()} <= {"ep-00", "ep-01", "ep-02"}


KILL_SCRIPT = """
import sys
sys.path.insert(0, {here!r})
from pathlib import Path
from helpers import synthetic_work
from skelpipe.execution import ExecutorOptions, run_stage
from skelpipe.synthetic import SyntheticEpisode
if __name__ == "__main__":
    eps = [SyntheticEpisode(frames, i) for i, frames in enumerate({frames!r})]
    run_stage(synthetic_work(Path(sys.argv[1]), eps), ExecutorOptions(executor={executor!r}, tasks=2, workers=2), quiet=True)
"""


def _name(p: psutil.Process) -> str:
    try:
        return p.name()
    except psutil.NoSuchProcess:
        return "?"


def _running(p: psutil.Process) -> bool:
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _left_alive(procs: list[psutil.Process], timeout_s: float) -> list[psutil.Process]:
    """Those of ``procs`` still running after up to ``timeout_s`` (zombies count as ended); they are killed."""
    deadline = time.monotonic() + timeout_s
    while (alive := [p for p in procs if _running(p)]) and time.monotonic() < deadline:
        time.sleep(0.1)
    for p in alive:                                                      # never leave them running
        p.kill()
    return alive


def _kill_after_first_episode(tmp_path: Path, executor: str, frames: list[int]) -> tuple[Path, Path, list[str]]:
    """Run KILL_SCRIPT in a subprocess and SIGKILL it once a rank committed an episode; checks
    that every process under it then ends and that the run was cut short. Returns the script,
    the dataset and the names of those processes."""
    script = tmp_path / "run.py"
    script.write_text(KILL_SCRIPT.format(here=str(HERE), executor=executor, frames=frames))
    root = tmp_path / "d"
    proc = subprocess.Popen([sys.executable, str(script), str(root)], env=os.environ | {"OMP_NUM_THREADS": "1"})
    episodes = root / ".skelpipe" / "episodes"
    deadline = time.monotonic() + 180
    procs: list[psutil.Process] = []
    names: list[str] = []
    while time.monotonic() < deadline and proc.poll() is None:
        if episodes.is_dir() and len(list(episodes.iterdir())) >= 1:      # a rank committed an episode
            procs = psutil.Process(proc.pid).children(recursive=True)
            names = [_name(p) for p in procs]
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    alive = _left_alive(procs, 15)
    assert alive == [], [(p.pid, _name(p)) for p in alive]
    assert len(list(episodes.iterdir())) < len(frames)                 # the run really was cut short
    return script, root, names


def test_a_killed_run_leaves_no_rank_behind_and_its_rerun_finishes_the_dataset(tmp_path):
    script, root, _ = _kill_after_first_episode(tmp_path, "datatrove", [300] * 4)
    subprocess.run([sys.executable, str(script), str(root)], env=os.environ | {"OMP_NUM_THREADS": "1"}, check=True,
                   timeout=300)
    ref = local_pool_dataset(tmp_path / "ref", [SyntheticEpisode(300, i) for i in range(4)])
    assert tree_digest(root) == tree_digest(ref.root)


RAY_KILL_FRAMES = [300, 300, 6000, 6000]  # each of the 2 ranks: a quick episode, then a slow one (~3 s)


def test_a_killed_ray_driver_leaves_no_ray_process_behind_and_its_rerun_finishes_the_dataset(tmp_path):
    """SIGKILL of the driver of a local Ray cluster once a rank committed an episode: every
    process of the cluster (daemons, agents, workers, their ranks) ends with it; the rerun makes
    only the missing episodes and gives the local pool's bytes, a valid dataset."""
    pytest.importorskip("ray", reason="the 'cluster' extra is not installed")
    from skelpipe.dataset.validate import validate

    started = time.time()
    _, root, names = _kill_after_first_episode(tmp_path, "ray", RAY_KILL_FRAMES)
    assert {"gcs_server", "raylet"} <= set(names) and any(n.startswith("ray::RankWorker") for n in names), names
    before = episode_mtimes(root)
    assert set(before) <= {"ep-00", "ep-01"}                            # killed while both slow episodes ran
    eps = [SyntheticEpisode(frames, i) for i, frames in enumerate(RAY_KILL_FRAMES)]
    again = run_stage(synthetic_work(root, eps), ExecutorOptions(executor="ray", tasks=2, workers=2), quiet=True)
    assert again.ranks_to_run == (0, 1)
    assert [r.key for r in again.results if not r.skipped] == [f"ep-{i:02d}" for i in range(4) if f"ep-{i:02d}" not in before]
    after = episode_mtimes(root)
    assert {k: after[k] for k in before} == before and len(after) == 4
    assert tree_digest(root) == tree_digest(local_pool_dataset(tmp_path / "ref", eps, workers=2).root)
    assert validate(root) == []
    assert _ray_processes(started) == []


def test_options_come_from_yaml_then_flags(tmp_path):
    cfg = tmp_path / "cluster.yaml"
    cfg.write_text("executor: slurm\npartition: cpu\ntasks: 64\ntime: '02:00:00'\nmem_per_cpu_gb: 4\n"
                   "ray_resources: {ssd: 1}\n")
    opts = load_executor_options(cfg, tasks=8)
    assert (opts.executor, opts.partition, opts.tasks, opts.time, opts.mem_per_cpu_gb) == ("slurm", "cpu", 8, "02:00:00", 4)
    cfg.write_text("executor: slurm\npartitoin: cpu\n")
    with pytest.raises(BadConfig, match="unknown executor option.*partitoin") as err:
        load_executor_options(cfg)
    assert err.value.path == str(cfg)
    with pytest.raises(BadConfig, match="needs a partition"):
        load_executor_options(None, executor="slurm")
    with pytest.raises(BadConfig, match="HH:MM:SS"):
        load_executor_options(None, executor="ray", time="two hours")


def test_a_missing_extra_is_one_line_naming_it():
    from skelpipe.execution.launch import _require

    with pytest.raises(MissingDependency) as err:
        _require("no_such_engine_module", "ray")
    assert "skelpipe[cluster]" in err.value.one_line() and "\n" not in err.value.one_line()


def test_cli_executor_errors_are_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "skelpipe.cli", "render-overlay", str(tmp_path), "--executor", "slurm"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.strip().count("\n") == 0 and "partition" in out.stderr


def test_a_gpu_estimator_gets_a_gpu_on_slurm_and_ray_for_its_stage_only(tmp_path):
    from skelpipe.execution.engines import EpisodeStep
    from skelpipe.execution.launch import _executor
    from skelpipe.human.estimators import EstimatorOptions, EstimatorResources, estimator_resources, register_estimator

    def factory(options, clip):  # a plug-in that declares a GPU
        raise AssertionError("not created here")

    factory.resources = lambda options: EstimatorResources(gpus=1)
    register_estimator("gpu_plugin", factory)
    assert estimator_resources("gpu_plugin", EstimatorOptions()).gpus == 1
    assert estimator_resources("replay", EstimatorOptions()).gpus == 0
    assert estimator_resources("wilor", EstimatorOptions(extra=(("device", "cuda:0"),))).gpus == 1
    work = synthetic_work(tmp_path / "d", EPISODES[:1])
    step = [EpisodeStep(work, 1, os.getpid(), str(tmp_path / "errors"), str(tmp_path / "reports"), True)]
    slurm = ExecutorOptions(executor="slurm", partition="gpu")
    gpu_args = _executor(slurm, step, 2, tmp_path / "a", 4, 1, "lift").get_sbatch_args()
    cpu_args = _executor(slurm, step, 2, tmp_path / "b", 4, 0, "ingest").get_sbatch_args()
    assert gpu_args["gpus"] == 1 and gpu_args["cpus-per-task"] == 4 and "gpus" not in cpu_args
    ray_gpu = _executor(ExecutorOptions(executor="ray"), step, 2, tmp_path / "c", 2, 1, "lift")
    ray_cpu = _executor(ExecutorOptions(executor="ray", ray_resources={"ssd": 1.0}), step, 2, tmp_path / "e", 2, 0, "ingest")
    assert (ray_gpu.gpus_per_task, ray_cpu.gpus_per_task, ray_cpu.cpus_per_task) == (1, 0, 2)
    assert ray_cpu.ray_remote_kwargs == {"resources": {"ssd": 1.0}}


def test_the_pack_job_gets_its_own_memory(tmp_path):
    """``--pack-mem`` (``pack_mem_gb``) sizes the pack job alone: the episode ranks keep
    ``--mem-per-cpu``; without it the pack job gets ``--mem-per-cpu`` as before."""
    from skelpipe.execution.engines import EpisodeStep
    from skelpipe.execution.launch import _executor, _pack_executor

    work = synthetic_work(tmp_path / "d", EPISODES[:1])
    step = [EpisodeStep(work, 1, os.getpid(), str(tmp_path / "errors"), str(tmp_path / "reports"), True)]
    yaml = tmp_path / "cluster.yaml"
    yaml.write_text("executor: slurm\npartition: cpu\nmem_per_cpu_gb: 2\npack_mem_gb: 16\n")
    slurm = load_executor_options(yaml, cpus_per_task=4)
    episodes = _executor(slurm, step, 8, tmp_path / "a", 4, 0, "ingest").get_sbatch_args()
    pack = _pack_executor(slurm, work, tmp_path / "errors", tmp_path / "a", "ingest").get_sbatch_args()
    assert (episodes["mem-per-cpu"], episodes["cpus-per-task"]) == ("2G", 4)
    assert (pack["mem-per-cpu"], pack["cpus-per-task"]) == ("16G", 1)              # 16 GiB on one CPU
    default = _pack_executor(slurm.replace(pack_mem_gb=None), work, tmp_path / "errors", tmp_path / "b", "ingest")
    assert default.get_sbatch_args()["mem-per-cpu"] == "2G"
    with pytest.raises(BadConfig, match="pack-mem: Slurm takes whole GiB"):
        _pack_executor(slurm.replace(pack_mem_gb=1.5), work, tmp_path / "errors", tmp_path / "c", "ingest")
    ray = _pack_executor(ExecutorOptions(executor="ray", mem_per_cpu_gb=1, pack_mem_gb=12), work, tmp_path / "errors",
                         tmp_path / "e", "ingest")
    assert (ray.mem_per_cpu_gb, ray.cpus_per_task, ray.gpus_per_task) == (12, 1, 0)
    with pytest.raises(BadConfig, match="pack-mem-gb: GiB > 0"):
        ExecutorOptions(pack_mem_gb=0)
