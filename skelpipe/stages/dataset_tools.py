"""Small dataset-level stages: validate, pack, stats, view, config-schema (each ``run_*`` takes
its config from :mod:`.configs` and prints what the command shows)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..dataset.files import write_json
from ..dataset.reader import DatasetReader
from ..dataset.stats import ActionNorm, KeypointStats, keypoint_stats_of
from ..dataset.validate import validate
from ..dataset.work import Dataset
from ..errors import BadConfig, BadDataset
from ..progress import echo, phase_progress
from .configs import ConfigSchemaConfig, PackConfig, StatsConfig, ValidateConfig, ViewConfig


def pack_dataset(root: Path, quiet: bool = False) -> bool:
    """Re-pack a dataset from its finished episodes, with a progress bar on stderr unless ``quiet``.
    Returns False when already up to date."""
    ds = Dataset.open(root)
    with ds.lock(), phase_progress(quiet) as progress:
        ds.clean_tmp()  # debris of interrupted (or sharded) runs
        return ds.pack(progress)


def validate_dataset(root: Path) -> list[str]:
    if not Path(root).exists():
        raise BadDataset(root, "dataset folder not found")
    return validate(root)


def run_validate(cfg: ValidateConfig) -> int:
    """Print every LeRobot v3.0 violation of the dataset (stdout); exit status 1 if any, else 0."""
    errors = validate_dataset(cfg.dataset)
    for line in errors:
        print(line)
    if not errors:
        print(f"{cfg.dataset}: valid LeRobot v3.0 dataset")
    return 1 if errors else 0


def run_pack(cfg: PackConfig) -> bool:
    """``skelpipe pack``: re-pack and say whether anything changed."""
    changed = pack_dataset(cfg.dataset, quiet=cfg.quiet)
    echo(f"{cfg.dataset}: {'packed' if changed else 'already up to date'}", cfg.quiet, markup=False)
    return changed


def run_stats(cfg: StatsConfig) -> KeypointStats:
    """``skelpipe stats``: :func:`compute_stats` and a summary line per file written."""
    s = compute_stats(cfg)
    echo(f"{cfg.out}: mean u,v,d = {tuple(round(x, 4) for x in s.mean)}, std = "
         f"{tuple(round(x, 4) for x in s.std)} over {s.count} valid points", markup=False)
    if cfg.action_out is not None:
        echo(f"{cfg.action_out}: action statistics of the robot datasets", markup=False)
    return s


def run_view(cfg: ViewConfig) -> list[Path]:
    """``skelpipe view``: open the dataset in Rerun (or write .rrd files, printed one per line)."""
    from ..viz import view

    if cfg.episode is not None:
        DatasetReader(cfg.dataset).episode_row(cfg.episode)  # out of range: one line naming the valid range
    paths = []
    for path in view(cfg.dataset, cfg.episode, cfg.out, web=cfg.web, web_port=cfg.web_port):
        print(path, flush=True)
        paths.append(path)
    return paths


def run_config_schema(cfg: ConfigSchemaConfig) -> dict:
    """``skelpipe config-schema KIND``: print the JSON Schema of that config file (for an editor's
    YAML plug-in): the embodiment, or the YAML that ``--executor-config`` / ``train --config`` /
    ``bench transfer --config`` read."""
    if cfg.kind == "embodiment":
        from ..robot.embodiment import embodiment_json_schema

        schema = embodiment_json_schema()
    else:
        schema = config_class(cfg.kind).model_json_schema()
    sys.stdout.write(json.dumps(schema, indent=2) + "\n")
    return schema


def config_class(kind: str) -> type:
    """The config model that a YAML file of ``kind`` (executor, train, transfer) holds."""
    if kind == "executor":
        from ..execution.options import ExecutorOptions

        return ExecutorOptions
    if kind == "train":
        from skelwam_model.training.config import TrainConfig

        return TrainConfig
    from ..bench.configs import TransferConfig

    return TransferConfig


def compute_stats(cfg: StatsConfig) -> KeypointStats:
    """Shared normalisation statistics over several datasets (human and robot together)."""
    if Path(cfg.out).is_dir():
        raise BadConfig(cfg.out, "--out is a folder; give the path of the .json file to write")
    parts = [keypoint_stats_of(Path(d)) for d in cfg.datasets]
    stats = KeypointStats.combine(parts)
    obj = stats.to_json() | {"datasets": [{"path": str(d), "count": p.count}
                                          for d, p in zip(cfg.datasets, parts)]}
    if cfg.action_out is not None:
        write_action_stats(cfg)
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(cfg.out, obj)
    return stats


def write_action_stats(cfg: StatsConfig) -> None:
    """Pooled per-dimension action mean / std (dataset units) over the datasets that have actions,
    in the ``action_stats.json`` form that ``train --action-stats`` reads."""
    if Path(cfg.action_out).is_dir():
        raise BadConfig(cfg.action_out, "--action-out is a folder; give the path of the .json file to write")
    robots = [Path(d) for d in cfg.datasets if "action" in DatasetReader(d).info["features"]]
    if not robots:
        raise BadConfig(cfg.action_out, "--action-out: none of the datasets has an 'action' feature")
    cfg.action_out.parent.mkdir(parents=True, exist_ok=True)
    write_json(cfg.action_out, ActionNorm.from_datasets(robots).to_json()
               | {"datasets": [str(d) for d in robots]})
