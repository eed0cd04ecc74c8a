"""Resume and identity: a rerun does no work; a changed config redoes exactly that episode;
worker count never changes the bytes."""

import hashlib
from pathlib import Path

from skelpipe.dataset import Dataset
from skelpipe.execution import run_jobs
from skelpipe.execution.work import EpisodeJob
from skelpipe.hashing import identity_key
from skelpipe.synthetic import SyntheticEpisode, synthetic_spec, write_synthetic_episode


def jobs_for(episodes):
    return [EpisodeJob(f"ep-{e.seed}", identity_key([str(e.seed)], e.__dict__, "test"), e) for e in episodes]


def tree_digest(root: Path) -> dict[str, str]:
    out = {}
    for sub in ("meta", "data", "videos"):
        for p in sorted((root / sub).rglob("*")):
            if p.is_file():
                out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def test_second_run_does_no_work_and_changed_config_redoes_it(tmp_path):
    eps = [SyntheticEpisode(8, 0), SyntheticEpisode(8, 1)]
    ds = Dataset.create_or_open(tmp_path / "d", synthetic_spec())
    first = run_jobs(ds, jobs_for(eps), write_synthetic_episode, workers=1, quiet=True)
    assert [r.skipped for r in first] == [False, False]
    assert ds.pack() is True
    again = run_jobs(ds, jobs_for(eps), write_synthetic_episode, workers=1, quiet=True)
    assert [r.skipped for r in again] == [True, True]
    assert ds.pack() is False                                   # nothing to repack
    changed = [eps[0], SyntheticEpisode(10, 1, task="other")]
    third = run_jobs(ds, jobs_for(changed), write_synthetic_episode, workers=1, quiet=True)
    assert [r.skipped for r in third] == [True, False]
    assert ds.pack() is True
    assert ds.record("ep-1")["length"] == 10 and ds.record("ep-1")["task"] == "other"


def test_workers_1_and_2_give_identical_bytes(tmp_path):
    eps = [SyntheticEpisode(10 + i, i) for i in range(4)]
    digests = []
    for workers in (1, 2):
        ds = Dataset.create_or_open(tmp_path / f"w{workers}", synthetic_spec())
        run_jobs(ds, jobs_for(eps), write_synthetic_episode, workers=workers, quiet=True)
        ds.pack()
        digests.append(tree_digest(ds.root))
    assert digests[0] == digests[1] and len(digests[0]) >= 7


def test_rerun_after_a_crash_mid_episode_resumes(tmp_path):
    """A worker that dies mid-episode leaves only tmp/ debris; the rerun finishes the work."""
    ds = Dataset.create_or_open(tmp_path / "d", synthetic_spec())
    w = ds.writer("ep-0", "x")
    w.add_frame  # an unfinished writer: its folder lives in tmp/ only
    assert not ds.episode_dir("ep-0").exists()
    res = run_jobs(ds, jobs_for([SyntheticEpisode(5, 0)]), write_synthetic_episode, workers=1, quiet=True)
    assert not res[0].skipped and not any((ds.work / "tmp").iterdir())


def test_shards_then_pack_equal_a_single_run(tmp_path):
    eps = [SyntheticEpisode(6 + i, i) for i in range(5)]
    single = Dataset.create_or_open(tmp_path / "single", synthetic_spec())
    run_jobs(single, jobs_for(eps), write_synthetic_episode, workers=1, quiet=True)
    single.pack()
    sharded = Dataset.create_or_open(tmp_path / "sharded", synthetic_spec())
    for i in (1, 0):                                   # shards finish in any order
        with sharded.lock(shared=True):
            res = run_jobs(sharded, jobs_for(eps), write_synthetic_episode, workers=1, quiet=True, shard=(i, 2))
        assert [r.key for r in res] == [f"ep-{k}" for k in range(i, 5, 2)]
    sharded.pack()
    assert tree_digest(single.root) == tree_digest(sharded.root)
