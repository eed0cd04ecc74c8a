"""``skelpipe demo``: the whole pipeline end-to-end on bundled fixtures, in a few minutes on CPU.

1. generate two 3 s bimanual FR3 + XHand ROS 2 MCAPs and ingest them (``ingest-robot``): one
   for training, one held out (another trajectory seed) for evaluation;
2. lift the bundled human clip with MediaPipe (``lift-human``);
3. draw skeleton overlays on all three datasets (``render-overlay``);
4. validate the datasets and save one Rerun recording each;
5. cotrain the tiny model for a few steps and predict once (``train``, ``predict``);
6. evaluate the run open-loop on the held-out episode (``evaluate``).
"""

from __future__ import annotations

from pathlib import Path

from ..dataset.validate import validate
from ..errors import BadConfig, SkelpipeError
from ..progress import echo
from ..viz import view
from .configs import DemoConfig


def _check(root: Path) -> None:
    errors = validate(root)
    if errors:
        raise SkelpipeError(root, "demo dataset failed validation: " + "; ".join(errors))


def run_demo(cfg: DemoConfig) -> dict[str, Path]:
    """Make the demo datasets and run under ``cfg.out``; returns name -> path."""
    from .evaluate import EvaluateConfig
    from .evaluate import run_evaluate as evaluate
    from .ingest_robot import IngestRobotConfig, make_demo_bag
    from .ingest_robot import run_ingest_robot as ingest_robot
    from .lift_human import lift_demo
    from .render_overlay import RenderOverlayConfig
    from .render_overlay import run_render_overlay as render_overlay
    from .train import demo as train_demo

    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise BadConfig(out, "--out: exists and is not a folder (the demo writes several datasets into it)")
    out.mkdir(parents=True, exist_ok=True)
    robot, heldout, human = out / "robot", out / "robot_heldout", out / "human"
    echo("[bold]1/6[/bold] ingest-robot: generated FR3 + XHand bags -> robot and held-out robot datasets",
         cfg.quiet)
    for root, seed in ((robot, 0), (heldout, 1)):
        bag = make_demo_bag(out / "bags" / f"demo_fr3_xhand_{root.name}", seed=seed)
        ingest_robot(IngestRobotConfig(bags=(bag,), embodiment="fr3_xhand", out=root, task="wave both hands",
                                       workers=cfg.workers, quiet=cfg.quiet))
    echo("[bold]2/6[/bold] lift-human: bundled clip -> human dataset", cfg.quiet)
    lift_demo(human, quiet=cfg.quiet)
    echo("[bold]3/6[/bold] render-overlay on every dataset", cfg.quiet)
    made = {"robot": robot, "robot_heldout": heldout, "human": human}
    for root in made.values():
        render_overlay(RenderOverlayConfig(root, workers=cfg.workers, quiet=cfg.quiet))
    echo("[bold]4/6[/bold] validate and write Rerun recordings", cfg.quiet)
    for name, root in made.items():
        _check(root)
        view(root, 0, out / f"{name}.rrd")
    echo("[bold]5/6[/bold] train (tiny preset, cotrain) and predict", cfg.quiet)
    made["run"] = out / "run"
    train_demo(robot, human, made["run"], steps=cfg.train_steps, quiet=cfg.quiet)
    echo("[bold]6/6[/bold] evaluate the run on the held-out robot episode", cfg.quiet)
    made["eval"] = out / "run" / "eval"
    evaluate(EvaluateConfig(made["run"], (heldout,), out=made["eval"], quiet=cfg.quiet))
    for name, root in made.items():
        echo(f"[green]{name}[/green]: {root}", cfg.quiet)
    echo(f"open with: skelpipe view {robot}   (without a display: skelpipe view {robot} --web, "
         f"or copy {out}/robot.rrd to a machine with rerun)", cfg.quiet)
    return made
