"""Small dataset-level stages: pack, validate, stats, view."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..dataset.files import write_json
from ..dataset.reader import DatasetReader
from ..dataset.stats import ActionNorm, KeypointStats, keypoint_stats_of
from ..dataset.validate import validate
from ..dataset.work import Dataset
from ..errors import BadConfig, BadDataset
from ..progress import phase_progress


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


@dataclass(frozen=True)
class StatsConfig:
    """datasets: human and robot datasets together; out: the keypoint statistics JSON;
    action_out: also write the robot datasets' action statistics there (``--action-stats``)."""

    datasets: tuple[Path, ...]
    out: Path
    action_out: Path | None = None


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
