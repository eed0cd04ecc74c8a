"""The ``skelpipe`` command line: thin typer commands over ``skelpipe.stages``.

Every command maps user errors (SkelpipeError) to one line on stderr and exit code 2.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Annotated, Callable, Optional

import typer

from .errors import SkelpipeError

app = typer.Typer(
    help="skelpipe: robot bags and human videos -> LeRobot v3 datasets of 2.5-D hand keypoints "
         "and skeleton overlays, and the Skel-WAM model that trains on them.",
    no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
)

Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars (status lines are also suppressed).")]
Workers = Annotated[Optional[int], typer.Option("--workers", "-j", min=1,
                                                help="Episodes processed in parallel (processes; default: number of CPU cores).")]


def user_errors(fn: Callable) -> Callable:
    """Turn SkelpipeError into ``skelpipe: <file>: <problem>`` and exit code 2 (no traceback)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SkelpipeError as exc:
            typer.echo(f"skelpipe: error: {exc.one_line()}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            typer.echo("skelpipe: interrupted; finished episodes are kept and a rerun resumes", err=True)
            raise typer.Exit(130) from None
    return wrapper


# ---- dataset tools --------------------------------------------------------------------------

@app.command("validate")
@user_errors
def validate_cmd(dataset: Annotated[Path, typer.Argument(help="Dataset folder.")]) -> None:
    """Check a dataset against every LeRobot v3.0 rule: exit 0 if valid, else one line per violation and exit 1."""
    from .stages.dataset_tools import validate_dataset

    errors = validate_dataset(dataset)
    for line in errors:
        typer.echo(line)
    if errors:
        raise typer.Exit(1)
    typer.echo(f"{dataset}: valid LeRobot v3.0 dataset")


@app.command("pack")
@user_errors
def pack_cmd(dataset: Annotated[Path, typer.Argument(help="Dataset folder.")]) -> None:
    """Re-assemble the LeRobot v3 layout from finished episodes (atomic; every stage does this at its end)."""
    from .stages.dataset_tools import pack_dataset

    changed = pack_dataset(dataset)
    typer.echo(f"{dataset}: {'packed' if changed else 'already up to date'}", err=True)


@app.command("stats")
@user_errors
def stats_cmd(datasets: Annotated[list[Path], typer.Argument(help="One or more dataset folders (human and robot together).")],
              out: Annotated[Path, typer.Option("--out", "-o", help="Output JSON file (mean/std of u, v [unitless] and d [metres]).")]) -> None:
    """Compute the shared keypoint normalisation statistics over datasets."""
    from .stages.dataset_tools import StatsConfig, compute_stats

    s = compute_stats(StatsConfig(tuple(datasets), out))
    typer.echo(f"{out}: mean u,v,d = {tuple(round(x, 4) for x in s.mean)}, std = "
               f"{tuple(round(x, 4) for x in s.std)} over {s.count} valid points", err=True)


@app.command("view")
@user_errors
def view_cmd(dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
             episode: Annotated[Optional[int], typer.Option("--episode", "-e", min=0, help="Episode index (default: all).")] = None,
             out: Annotated[Optional[Path], typer.Option("-o", "--out", help="Write an .rrd file (or a folder of them) instead of spawning the viewer.")] = None) -> None:
    """Open a dataset in Rerun: videos, 2-D skeletons on the camera image, 3-D keypoints, state and action."""
    from .viz import view

    for path in view(dataset, episode, out):
        typer.echo(str(path))


@app.command("render-overlay")
@user_errors
def render_overlay_cmd(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder (robot or human).")],
        size: Annotated[int, typer.Option("--size", min=2, help="Overlay width and height in pixels (even; the model's input is 384).")] = 384,
        style: Annotated[str, typer.Option("--style", help="Drawing style: default, thin, bold or joints (markers only).")] = "default",
        frame_transform: Annotated[str, typer.Option("--frame-transform", help="How stored frames reach the overlay size: resize (whole frame) or centre_crop.")] = "resize",
        force: Annotated[bool, typer.Option("--force", help="Re-render episodes whose overlay is already up to date.")] = False,
        workers: Workers = None, quiet: Quiet = False) -> None:
    """Draw each frame's 2.5-D keypoints onto its RGB frame and add the video observation.images.overlay (repacked atomically)."""
    from .stages.render_overlay import RenderOverlayConfig, run

    r = run(RenderOverlayConfig(dataset, size, size, style, frame_transform, workers, force, quiet))
    if not quiet:
        typer.echo(f"{dataset}: overlays {r.width}x{r.height} ({r.frame_transform}): {r.rendered} rendered, "
                   f"{r.skipped} up to date", err=True)


@app.command("demo")
@user_errors
def demo_cmd(out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the demo datasets and .rrd files.")] = Path("demo_out"),
             workers: Workers = None, quiet: Quiet = False) -> None:
    """Run the pipeline end-to-end on bundled fixtures (bag -> robot dataset, clip -> human dataset, overlays, training)."""
    from .stages.demo import DemoConfig, run

    run(DemoConfig(out, workers, quiet))


def main() -> None:  # pragma: no cover - console entry
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
