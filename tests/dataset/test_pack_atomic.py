"""A pack killed at any moment (SIGKILL) leaves the previous dataset valid."""

import os
import signal
import subprocess
import sys
import time

from skelpipe.dataset import Dataset, DatasetReader
from skelpipe.dataset.validate import validate
from skelpipe.execution import run_jobs
from skelpipe.execution.work import EpisodeJob
from skelpipe.hashing import identity_key
from skelpipe.synthetic import SyntheticEpisode, write_synthetic, write_synthetic_episode

PACK = "import sys; from skelpipe.dataset import Dataset; Dataset.open(sys.argv[1]).pack()"


def test_sigkill_during_pack_leaves_previous_dataset_valid(tmp_path):
    root = tmp_path / "d"
    write_synthetic(root, [SyntheticEpisode(20, i) for i in range(3)])
    assert validate(root) == [] and DatasetReader(root).num_episodes == 3
    # add episodes to the work area, then pack them in a subprocess we kill at varied moments
    ds = Dataset.open(root)
    more = [SyntheticEpisode(40, i) for i in range(3, 12)]
    run_jobs(ds, [EpisodeJob(f"synthetic-{e.seed:03d}", identity_key([str(e.seed)], e.__dict__, "synthetic"), e)
                  for e in more], write_synthetic_episode, workers=1, quiet=True)
    packs = root / ".skelpipe" / "packs"
    killed_midway = 0
    for extra_delay in (0.0, 0.02, 0.05, 0.1, 0.2):
        proc = subprocess.Popen([sys.executable, "-c", PACK, str(root)])
        while proc.poll() is None and not any(p.name.endswith(".building") for p in packs.iterdir()):
            time.sleep(0.005)                                     # wait until the new pack is being built
        time.sleep(extra_delay)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            killed_midway += 1
        errors = validate(root)
        assert errors == [], errors
        assert DatasetReader(root).num_episodes in (3, 12)       # old or new, never a mix
        if DatasetReader(root).num_episodes == 12:
            break
    assert killed_midway >= 1
    Dataset.open(root).pack()
    assert validate(root) == [] and DatasetReader(root).num_episodes == 12
