"""The ``local`` executor: every item (or ``--shard I/N``'s) in this machine's process pool,
then ``finish`` and the pack, under the dataset's lock."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from ..dataset.work import Dataset, stage_dataset
from ..progress import phase_progress
from .work import StageRun, StageWork, run_items


@contextmanager
def _locked(work: StageWork, shared: bool) -> Iterator[Dataset]:
    """The work's dataset under its lock: created when the work has a spec (and removed again if
    the run fails before it ever existed), else opened."""
    if work.spec is not None:
        with stage_dataset(work.root, work.spec, shared=shared) as ds:
            yield ds
        return
    ds = Dataset.open(work.root)
    with ds.lock(shared=shared):
        yield ds


def run_local(work: StageWork, workers: int | None = None, quiet: bool = False,
              shard: tuple[int, int] | None = None) -> StageRun:
    """Run ``work`` here with ``workers`` processes (None: one per CPU). ``shard=(i, n)``: only
    items ``i, i+n, ...``, under the shared lock and without packing (one of n machines sharing
    the dataset folder; ``skelpipe pack`` once every shard is done). The first user error of any
    item is re-raised after the pool stops; finished items stay in the work area (a rerun
    resumes), but ``finish`` and the pack only run once every item succeeded, so a failed run
    leaves the dataset's files as they were. A work that does not pack only reads the dataset
    and holds the shared lock."""
    with _locked(work, shared=shard is not None or not work.pack) as ds:
        if shard is None and work.pack:
            ds.clean_tmp()
        results = run_items(work, ds, None if shard is None else work.rank_indices(*shard), workers, quiet)
        work.finish(ds)
        packed = False
        if work.pack and shard is None:
            with phase_progress(quiet) as progress:
                packed = bool(ds.pack(progress))
    return StageRun(tuple(results), packed)


__all__ = ["run_local"]
