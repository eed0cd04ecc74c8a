"""``skelpipe demo``: the whole pipeline end-to-end on bundled fixtures, in a few minutes on CPU."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..dataset.validate import validate
from ..errors import SkelpipeError
from ..progress import echo
from ..viz import view


@dataclass(frozen=True)
class DemoConfig:
    out: Path
    workers: int | None = None
    quiet: bool = False


def _check(root: Path) -> None:
    errors = validate(root)
    if errors:
        raise SkelpipeError(root, "demo dataset failed validation: " + "; ".join(errors))


def run(cfg: DemoConfig) -> dict[str, Path]:
    """Write the demo datasets under ``cfg.out``, validate them and save one .rrd per dataset."""
    from ..dataset.synthetic import SyntheticEpisode, write_synthetic

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    made: dict[str, Path] = {}
    root = out / "synthetic"
    write_synthetic(root, [SyntheticEpisode(30, 0), SyntheticEpisode(24, 1, "clap")],
                    workers=cfg.workers or 1, quiet=cfg.quiet)
    _check(root)
    made["synthetic"] = root
    from .lift_human import lift_demo

    lift_demo(out / "human", quiet=cfg.quiet)
    made["human"] = out / "human"
    _check(made["human"])
    for name, root in made.items():
        view(root, 0, out / f"{name}.rrd")
        echo(f"[green]{name}[/green]: {root} (valid; open with `skelpipe view {root}`)", cfg.quiet)
    return made
