"""skelpipe's datatrove pieces: the episode and pack ``PipelineStep``s and a local executor that
honours ``--quiet`` in its rank processes. Imports datatrove (the ``cluster`` extra)."""

from __future__ import annotations

from typing import Any

from datatrove.executor import LocalPipelineExecutor
from datatrove.pipeline.base import PipelineStep

from ..errors import SkelpipeError
from .work import StageWork, quiet_datatrove, record_error, run_pack, run_rank


class EpisodeStep(PipelineStep):
    """Rank ``rank`` of ``world_size``: make its unfinished episodes (see :func:`run_rank`)."""

    name = "skelpipe episodes"
    type = "skelpipe"

    def __init__(self, work: StageWork, episode_workers: int, driver_pid: int, errors_dir: str, reports_dir: str,
                 quiet: bool):
        super().__init__()
        self.work, self.episode_workers, self.driver_pid = work, episode_workers, driver_pid
        self.errors_dir, self.reports_dir, self.quiet = errors_dir, reports_dir, quiet

    def run(self, data: Any = None, rank: int = 0, world_size: int = 1):
        quiet_datatrove(self.quiet)
        try:
            counts = run_rank(self.work, rank, world_size, self.episode_workers, self.driver_pid, self.reports_dir)
        except SkelpipeError as exc:
            record_error(self.errors_dir, rank, exc.one_line())
            raise
        for name, value in counts.items():
            self.stat_update(name, value=value, unit="rank")
        return data

class PackStep(PipelineStep):
    """The final step: finish and pack the dataset (one task, after every rank)."""

    name = "skelpipe pack"
    type = "skelpipe"

    def __init__(self, work: StageWork, errors_dir: str, quiet: bool):
        super().__init__()
        self.work, self.errors_dir, self.quiet = work, errors_dir, quiet

    def run(self, data: Any = None, rank: int = 0, world_size: int = 1):
        quiet_datatrove(self.quiet)
        try:
            self.stat_update("repacked", value=int(run_pack(self.work)), unit="pack")
        except SkelpipeError as exc:
            record_error(self.errors_dir, "pack", exc.one_line())
            raise
        return data


class QuietLocalExecutor(LocalPipelineExecutor):
    """datatrove's LocalPipelineExecutor; with ``quiet`` its ranks log only to their log files."""

    def __init__(self, *args: Any, quiet: bool = False, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.quiet = quiet

    def _run_for_rank(self, rank: int, local_rank: int = 0, node_rank: int = -1):
        quiet_datatrove(self.quiet)
        return super()._run_for_rank(rank, local_rank, node_rank)
