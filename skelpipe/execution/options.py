"""Executor options: flags or a small YAML file (``--executor-config``), flags winning.

Units: ``time`` is Slurm's wall-clock limit per task (``HH:MM:SS`` or ``D-HH:MM:SS``);
``mem_per_cpu_gb`` is GiB of memory per CPU of an episode rank, ``pack_mem_gb`` GiB of memory of
the pack step (one CPU; default ``mem_per_cpu_gb``); ``cpus_per_task`` counts CPUs (episodes a task
processes at once); ``tasks`` counts datatrove ranks (each a list of episodes); ``workers``
counts ranks run at the same time (-1: all). ``ray_resources`` are Ray custom resources
(``{name: amount}``) every task of the stage requests.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, ClassVar

from pydantic import field_validator, model_validator

from ..config import StageConfig, one_of, option
from ..errors import BadConfig

EXECUTORS = ("local", "datatrove", "slurm", "ray")
_SLURM_TIME = re.compile(r"^(\d+-)?\d{1,3}(:\d{2}){0,2}$")


class ExecutorOptions(StageConfig):
    """Where and how the episodes of one stage run (units in the module docstring and each field).

    executor: local (skelpipe's process pool), datatrove (datatrove's LocalPipelineExecutor on
    this machine), slurm (SlurmPipelineExecutor: sbatch job arrays) or ray (RayPipelineExecutor).
    """

    config_flag: ClassVar[str | None] = "--executor-config"
    config_name: ClassVar[str] = "executor"
    config_help: ClassVar[str] = ("executor options (keys: executor, tasks, workers, cpus_per_task, mem_per_cpu_gb, "
                                  "pack_mem_gb, partition, time, qos, job_name, ray_address, ray_resources, "
                                  "logging_dir)")

    executor: str = option("local", "Where episodes run: local (this machine's process pool), datatrove (datatrove's "
                                    "local executor), slurm (sbatch job arrays) or ray (a Ray cluster); needs the "
                                    "'cluster' extra except for local. See docs/scaling.md.")
    tasks: int | None = option(None, "Executor tasks (ranks), each a list of episodes (default: datatrove one per CPU "
                                     "core; slurm/ray one per episode).", ge=1)
    workers: int = option(-1, "Ranks running at once (-1: all).", cli=False)
    cpus_per_task: int = option(1, "CPUs per task (slurm, ray); also episodes a task makes at once.", ge=1)
    mem_per_cpu_gb: float = option(2.0, "Memory per CPU of each episode task in GiB (slurm: whole GiB; ray).",
                                   flag="--mem-per-cpu")
    pack_mem_gb: float | None = option(None, "Memory of the pack step in GiB, which runs on one CPU (slurm: whole GiB; "
                                             "ray; default: --mem-per-cpu).", flag="--pack-mem")
    partition: str | None = option(None, "Slurm partition (required for --executor slurm).")
    time: str = option("04:00:00", "Slurm wall-clock limit per task, HH:MM:SS or D-HH:MM:SS.")
    qos: str | None = option(None, "Slurm QOS.", cli=False)
    job_name: str | None = option(None, "Slurm job name (default skelpipe-<stage>).", cli=False)
    ray_address: str | None = option(None, "Ray cluster to join, e.g. ray://head:10001 (default: start a local one "
                                           "on 127.0.0.1 for this run).")
    ray_resources: dict[str, float] = option({}, "Ray custom resources per task, NAME=AMOUNT[,NAME=AMOUNT] "
                                                 "(YAML: a mapping).", cli_type="str")
    logging_dir: Path | None = option(None, "datatrove's logs, stats and completions/ (default "
                                            "DATASET/.skelpipe/executors/<stage>-<digest>).")

    @field_validator("executor")
    @classmethod
    def _known(cls, value: str) -> str:
        return one_of(value, EXECUTORS)

    @field_validator("tasks", "cpus_per_task", mode="before")
    @classmethod
    def _count(cls, value: Any) -> Any:
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
            raise ValueError(f"a whole number >= 1, got {value!r}")
        return value

    @field_validator("workers", mode="before")
    @classmethod
    def _workers(cls, value: Any) -> Any:
        if not isinstance(value, int) or isinstance(value, bool) or (value < 1 and value != -1):
            raise ValueError(f"a whole number >= 1 (or -1: all tasks at once), got {value!r}")
        return value

    @field_validator("mem_per_cpu_gb", "pack_mem_gb", mode="before")
    @classmethod
    def _memory(cls, value: Any) -> Any:
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0):
            raise ValueError(f"GiB > 0, got {value!r}")
        return value

    @property
    def pack_memory_gb(self) -> float:
        """GiB of memory of the pack step (one CPU): ``pack_mem_gb``, else ``mem_per_cpu_gb``."""
        return self.mem_per_cpu_gb if self.pack_mem_gb is None else self.pack_mem_gb

    @field_validator("time", mode="before")
    @classmethod
    def _time(cls, value: Any) -> str:
        if not _SLURM_TIME.match(str(value)):
            raise ValueError(f"Slurm wall-clock limit HH:MM:SS or D-HH:MM:SS, got {value!r}")
        return str(value)

    @field_validator("ray_resources", mode="before")
    @classmethod
    def _resources(cls, value: Any) -> Any:
        if isinstance(value, str):
            value = parse_ray_resources(value)
        if not isinstance(value, dict) or not all(
                isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                for k, v in value.items()):
            raise ValueError(f"a mapping of resource name to amount > 0, got {value!r}")
        return value

    @model_validator(mode="after")
    def _slurm_needs_partition(self) -> ExecutorOptions:
        if self.executor == "slurm" and not self.partition:
            raise ValueError("partition: --executor slurm needs a partition (--partition or 'partition:' in the YAML)")
        return self


def parse_ray_resources(text: str | None) -> dict[str, float] | None:
    """``"ssd=1,big_mem=0.5"`` -> ``{"ssd": 1.0, "big_mem": 0.5}``; None stays None."""
    if text is None:
        return None
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise BadConfig(None, f"--ray-resources: expected NAME=AMOUNT[,NAME=AMOUNT], got {text!r}") from None
        if not sep or not name.strip():
            raise BadConfig(None, f"--ray-resources: expected NAME=AMOUNT[,NAME=AMOUNT], got {text!r}")
    return out


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """``"I/N"`` (0 <= I < N) -> (I, N); None stays None."""
    if text is None:
        return None
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise BadConfig(None, f"--shard must look like I/N (e.g. 0/8), got {text!r}") from None
    if not 0 <= i < n:
        raise BadConfig(None, f"--shard {text}: need 0 <= I < N")
    return i, n


def shard_value(cls, value: Any) -> tuple[int, int] | None:
    """A config's ``shard`` from ``"I/N"`` or ``(I, N)`` (a pydantic before-validator)."""
    if value is None:
        return None
    if isinstance(value, str):
        try:
            return parse_shard(value)
        except BadConfig as exc:
            raise ValueError(exc.problem.removeprefix("--shard ")) from None
    i, n = value
    if not 0 <= int(i) < int(n):
        raise ValueError(f"need 0 <= I < N, got {i}/{n}")
    return int(i), int(n)


def load_executor_options(config: Path | None = None, **flags: Any) -> ExecutorOptions:
    """Options from the YAML file ``config`` (keys = the field names of ExecutorOptions), then
    every flag that is not None on top."""
    given = {k: v for k, v in flags.items() if v is not None}
    return ExecutorOptions(**given) if config is None else ExecutorOptions.from_yaml(config, **given)


__all__ = ["EXECUTORS", "ExecutorOptions", "load_executor_options", "parse_ray_resources", "parse_shard", "shard_value"]
