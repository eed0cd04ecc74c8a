"""Pool workers die with their parent, and a new run never races with the workers of an old one
(issue 12: a SIGKILL of the main process left workers committing episodes for 42 s and more)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from skelpipe.dataset import Dataset, DatasetReader
from skelpipe.dataset import work as work_module
from skelpipe.dataset.validate import validate
from skelpipe.errors import BadDataset
from skelpipe.synthetic import SyntheticEpisode, write_synthetic

EPISODES = [SyntheticEpisode(600, i) for i in range(8)]
WRITE = ("import sys; from skelpipe.synthetic import SyntheticEpisode, write_synthetic; "
         "write_synthetic(sys.argv[1], [SyntheticEpisode(600, i) for i in range(8)], workers=2)")


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def test_sigkill_of_the_main_process_kills_its_workers(tmp_path):
    root = tmp_path / "d"
    proc = subprocess.Popen([sys.executable, "-c", WRITE, str(root)], env=os.environ | {"OMP_NUM_THREADS": "1"})
    tmp = root / ".skelpipe" / "tmp"
    deadline = time.monotonic() + 120
    workers: list[psutil.Process] = []
    while time.monotonic() < deadline and proc.poll() is None:
        if tmp.is_dir() and any(tmp.iterdir()):               # a worker is writing an episode
            workers = psutil.Process(proc.pid).children(recursive=True)
            if len(workers) >= 2:
                break
        time.sleep(0.01)
    assert proc.poll() is None and len(workers) >= 2, "the run ended before its workers could be seen"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while _alive(workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    survivors = _alive(workers)
    for p in survivors:                                       # never leave them running, even on failure
        p.kill()
    assert survivors == [], [p.pid for p in survivors]
    finished = sorted(p.name for p in (root / ".skelpipe" / "episodes").iterdir())
    time.sleep(1.0)
    assert sorted(p.name for p in (root / ".skelpipe" / "episodes").iterdir()) == finished  # no late commits
    assert len(finished) < len(EPISODES)
    write_synthetic(root, EPISODES, workers=2)                # the rerun resumes and completes
    assert validate(root) == [] and DatasetReader(root).num_episodes == len(EPISODES)


HOLD = ("import fcntl, sys, time; f = open(sys.argv[1], 'a'); fcntl.flock(f, fcntl.LOCK_SH); "
        "print('held', flush=True); time.sleep(60)")


def test_a_new_run_waits_for_and_refuses_live_workers_of_an_old_run(tmp_path, monkeypatch):
    root = tmp_path / "d"
    write_synthetic(root, EPISODES[:1])
    ds = Dataset.open(root)
    # a real process holding the worker lock, as a worker of an earlier run does while it lives
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(ds.worker_lock_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        monkeypatch.setattr(work_module, "ORPHAN_WAIT_S", 0.5)
        with pytest.raises(BadDataset, match="worker processes of an earlier skelpipe run"):
            with ds.lock():
                pass
        with ds.lock(shared=True):                            # shard runs share the dataset with workers
            pass
    finally:
        holder.kill()
        holder.wait()
    with ds.lock():                                           # once they are gone, the run proceeds
        pass
