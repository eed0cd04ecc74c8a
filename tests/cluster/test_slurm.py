"""Slurm for real: a one-node cluster (Debian's slurm-wlm + munge) started by the fixture; the
stage's ranks run as an sbatch job array and the pack as a job that depends on it, with its own
memory (``pack_mem_gb``). Skipped, with
the reason, where the packages are missing (apt-get install slurmctld slurmd slurm-client munge)."""

from __future__ import annotations

import pytest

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
