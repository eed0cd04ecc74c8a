"""Executor options: flags or a small YAML file (``--executor-config``), flags winning.

Units: ``time`` is Slurm's wall-clock limit per task (``HH:MM:SS`` or ``D-HH:MM:SS``);
``mem_per_cpu_gb`` is GiB of memory per CPU; ``cpus_per_task`` counts CPUs (episodes a task
processes at once); ``tasks`` counts datatrove ranks (each a list of episodes); ``workers``
counts ranks run at the same time (-1: all). ``ray_resources`` are Ray custom resources
(``{name: amount}``) every task of the stage requests.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from ..errors import BadConfig

EXECUTORS = ("local", "datatrove", "slurm", "ray")
_SLURM_TIME = re.compile(r"^(\d+-)?\d{1,3}(:\d{2}){0,2}$")


@dataclass(frozen=True)
class ExecutorOptions:
    """Where and how the episodes of one stage run (units in the module docstring).

    executor: local (skelpipe's process pool), datatrove (datatrove's LocalPipelineExecutor on
    this machine), slurm (SlurmPipelineExecutor: sbatch job arrays) or ray (RayPipelineExecutor).
    logging_dir: datatrove's logs, stats and ``completions/`` (default:
    ``DATASET/.skelpipe/executors/<stage>-<digest>``). ray_address: a running cluster
    (``ray://host:10001`` or ``host:6379``; default: start a local one for this run).
    """

    executor: str = "local"
    tasks: int | None = None
    workers: int = -1
    cpus_per_task: int = 1
    mem_per_cpu_gb: float = 2.0
    partition: str | None = None
    time: str = "04:00:00"
    qos: str | None = None
    job_name: str | None = None
    ray_address: str | None = None
    ray_resources: dict[str, float] = field(default_factory=dict)
    logging_dir: Path | None = None

    def __post_init__(self) -> None:
        if self.executor not in EXECUTORS:
            raise BadConfig(None, f"executor: one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        for name in ("tasks", "cpus_per_task"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise BadConfig(None, f"{name.replace('_', '-')}: a whole number >= 1, got {value!r}")
        if not isinstance(self.workers, int) or (self.workers < 1 and self.workers != -1):
            raise BadConfig(None, f"workers: a whole number >= 1 (or -1: all tasks at once), got {self.workers!r}")
        if not isinstance(self.mem_per_cpu_gb, (int, float)) or self.mem_per_cpu_gb <= 0:
            raise BadConfig(None, f"mem-per-cpu: GiB per CPU > 0, got {self.mem_per_cpu_gb!r}")
        if not _SLURM_TIME.match(str(self.time)):
            raise BadConfig(None, f"time: Slurm wall-clock limit HH:MM:SS or D-HH:MM:SS, got {self.time!r}")
        if self.executor == "slurm" and not self.partition:
            raise BadConfig(None, "partition: --executor slurm needs a partition (--partition or 'partition:' in the YAML)")
        if not isinstance(self.ray_resources, dict) or not all(
                isinstance(k, str) and isinstance(v, (int, float)) and v > 0 for k, v in self.ray_resources.items()):
            raise BadConfig(None, f"ray_resources: a mapping of resource name to amount > 0, got {self.ray_resources!r}")
        if self.logging_dir is not None:
            object.__setattr__(self, "logging_dir", Path(self.logging_dir))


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


def load_executor_options(config: Path | None = None, **flags: Any) -> ExecutorOptions:
    """Options from the YAML file ``config`` (keys = the field names of ExecutorOptions), then
    every flag that is not None on top."""
    import yaml

    values: dict[str, Any] = {}
    if config is not None:
        try:
            obj = yaml.safe_load(Path(config).read_text()) or {}
        except OSError as exc:
            raise BadConfig(config, f"executor config unreadable ({exc.strerror or exc.__class__.__name__})") from None
        except yaml.YAMLError:
            raise BadConfig(config, "executor config is not valid YAML") from None
        if not isinstance(obj, dict):
            raise BadConfig(config, "executor config must be a mapping of option: value")
        known = {f.name for f in fields(ExecutorOptions)}
        unknown = sorted(set(obj) - known)
        if unknown:
            raise BadConfig(config, f"unknown executor option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        values.update(obj)
    values.update({k: v for k, v in flags.items() if v is not None})
    try:
        return ExecutorOptions(**values)
    except BadConfig as exc:
        raise BadConfig(config, exc.problem) if config is not None and exc.path is None else exc from None


__all__ = ["EXECUTORS", "ExecutorOptions", "load_executor_options", "parse_ray_resources", "parse_shard", "replace"]
