"""Slurm for real: a one-node cluster (Debian's slurm-wlm + munge) started by the fixture; the
stage's ranks run as an sbatch job array and the pack as a job that depends on it, with its own
memory (``pack_mem_gb``); an array task killed with SIGKILL leaves no dataset, and the rerun
resubmits only its rank. Skipped, with the reason, where the packages are missing (apt-get
install slurmctld slurmd slurm-client munge)."""

from __future__ import annotations

import json
import subprocess
import time

import psutil
import pytest

from skelpipe.dataset.validate import validate
from skelpipe.execution import ExecutorOptions, run_stage
from skelpipe.synthetic import SyntheticEpisode

from . import slurm_cluster
from .helpers import episode_mtimes, local_pool_dataset, synthetic_work, tree_digest

pytest.importorskip("datatrove", reason="the 'cluster' extra is not installed")

EPISODES = [SyntheticEpisode(6 + i, i) for i in range(4)]


@pytest.fixture
def slurm(tmp_path_factory, monkeypatch):
    reason = slurm_cluster.unavailable()
    if reason:
        pytest.skip(reason)
    cluster = slurm_cluster.start(tmp_path_factory.mktemp("slurm"))
    monkeypatch.setenv("SLURM_CONF", str(cluster.conf))
    try:
        yield cluster
    finally:
        cluster.stop()


def test_slurm_job_array_then_dependent_pack_gives_the_local_pool_bytes(slurm, tmp_path):
    opts = ExecutorOptions(executor="slurm", tasks=2, partition="debug", time="00:10:00", mem_per_cpu_gb=1,
                           pack_mem_gb=2)
    first = run_stage(synthetic_work(tmp_path / "d", EPISODES), opts, quiet=True)
    assert first.ranks_to_run == (0, 1) and all(int(j) > 0 for j in first.job_ids)
    slurm.wait_idle(240)
    ref = local_pool_dataset(tmp_path / "ref", EPISODES)
    logs = first.logging_dir
    assert tree_digest(tmp_path / "d") == tree_digest(ref.root), sorted(p.name for p in logs.rglob("*"))
    assert sorted(p.name for p in (logs / "episodes" / "completions").iterdir()) == ["00000", "00001"]
    script = (logs / "episodes" / "launch_script.slurm").read_text()
    assert "#SBATCH --partition=debug" in script and "#SBATCH --mem-per-cpu=1G" in script
    pack_script = (logs / "pack" / "launch_script.slurm").read_text()          # --pack-mem: the pack job's own
    assert "#SBATCH --mem-per-cpu=2G" in pack_script and "#SBATCH --cpus-per-task=1" in pack_script
    before = episode_mtimes(tmp_path / "d")
    again = run_stage(synthetic_work(tmp_path / "d", EPISODES), opts, quiet=True)
    assert again.ranks_to_run == () and again.job_ids[0] == -1   # no episode job submitted
    slurm.wait_idle(120)
    assert episode_mtimes(tmp_path / "d") == before and tree_digest(tmp_path / "d") == tree_digest(ref.root)


# rank 0: ep-00, ep-02 (quick); rank 1: ep-01 (quick), then ep-03 (10,000 frames, a few seconds)
KILLED = [SyntheticEpisode(30, 0), SyntheticEpisode(30, 1), SyntheticEpisode(30, 2), SyntheticEpisode(10_000, 3)]


def _squeue(*args: str) -> str:
    return subprocess.run(["squeue", "-h", *args], capture_output=True, text=True, check=True).stdout.strip()


def _task_processes(array_job: int, task: int) -> list[psutil.Process]:
    """The processes of array task ``task`` on this node (its batch script, srun and the rank)."""
    out = []
    for p in psutil.process_iter():
        try:
            env = p.environ()
        except (psutil.AccessDenied, psutil.NoSuchProcess, psutil.ZombieProcess):
            continue
        if env.get("SLURM_ARRAY_JOB_ID") == str(array_job) and env.get("SLURM_ARRAY_TASK_ID") == str(task):
            out.append(p)
    return out


def _until(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what} not within {timeout_s} s; squeue: {_squeue('-o', '%i %T %r')}"
        time.sleep(0.05)


def test_a_killed_array_task_packs_nothing_and_the_rerun_resubmits_only_its_rank(slurm, tmp_path):
    """SIGKILL of a running array task (``scancel --signal=KILL``) once it committed an episode:
    its processes end, the pack job never runs; the rerun resubmits that rank only, keeps the
    finished episodes and gives the local pool's bytes, a valid dataset."""
    opts = ExecutorOptions(executor="slurm", tasks=2, partition="debug", time="00:10:00", mem_per_cpu_gb=1)
    root = tmp_path / "d"
    episodes, first = root / ".skelpipe" / "episodes", run_stage(synthetic_work(root, KILLED), opts, quiet=True)
    array, pack = first.job_ids
    completions = first.logging_dir / "episodes" / "completions"
    _until(lambda: (completions / "00000").exists() and (episodes / "ep-01").exists(),
           120, "rank 0 finished and rank 1 committed ep-01")
    rank1 = _task_processes(array, 1)
    assert any("launch_pickled_pipeline" in " ".join(p.cmdline()) for p in rank1)
    assert not (completions / "00001").exists() and not (episodes / "ep-03").exists()   # rank 1 is still at work
    subprocess.run(["scancel", "--signal=KILL", f"{array}_1"], check=True)
    gone, alive = psutil.wait_procs(rank1, timeout=30)
    assert alive == [], [p.cmdline() for p in alive]
    # afterok can never be met: the pack job stays pending and nothing is packed
    _until(lambda: _squeue("-j", str(pack), "-o", "%T %r") == "PENDING DependencyNeverSatisfied", 60,
           "the pack job waiting on a dependency that can never be met")
    assert sorted(p.name for p in episodes.iterdir()) == ["ep-00", "ep-01", "ep-02"] and not (root / "meta").exists()
    subprocess.run(["scancel", *_squeue("-o", "%i").split()], check=True)   # what an operator does with them
    slurm.wait_idle(60)
    before = episode_mtimes(root)
    again = run_stage(synthetic_work(root, KILLED), opts, quiet=True)
    assert again.ranks_to_run == (1,) and [r.key for r in again.results if not r.skipped] == ["ep-03"]
    assert json.loads((again.logging_dir / "episodes" / "ranks_to_run.json").read_text()) == [1]
    assert "#SBATCH --array=0-0" in (again.logging_dir / "episodes" / "launch_script.slurm").read_text()
    slurm.wait_idle(240)
    after = episode_mtimes(root)
    assert {k: after[k] for k in before} == before and sorted(after) == [f"ep-{i:02d}" for i in range(4)]
    assert tree_digest(root) == tree_digest(local_pool_dataset(tmp_path / "ref", KILLED).root)
    assert validate(root) == []
