"""The ``skelpipe`` command line: thin typer commands over ``skelpipe.stages``.

Every command maps user errors (SkelpipeError) to one line on stderr and exit code 2.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import click
import typer
import typer.core

from skelwam_model.training.config import TrainConfig

from .commands import config_command
from .errors import SkelpipeError
from .stages.configs import EncodeConfig, IngestRobotConfig, LiftHumanConfig, RenderOverlayConfig

# typer >= 0.29 vendors click as typer._click; older typer uses click itself
_click_errors = getattr(typer.core, "_click", click).exceptions


class _OneLineUsageErrors(typer.core.TyperGroup):
    """Option and usage errors (``--workers 0``, an unknown option) as one line and exit code 2,
    like every other error, instead of click's boxed multi-line message."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _click_errors.ClickException as exc:
            ctx = getattr(exc, "ctx", None)
            if exc.__class__.__name__ == "NoArgsIsHelpError":  # bare `skelpipe` / `skelpipe CMD`: the help
                typer.echo(ctx.get_help() if ctx is not None else exc.format_message(), err=True)
            else:
                where = f" (see {ctx.command_path} --help)" if ctx is not None else ""
                typer.echo(f"skelpipe: error: {' '.join(exc.format_message().split())}{where}", err=True)
            sys.exit(exc.exit_code)
        except (typer.Abort, getattr(_click_errors, "Abort", typer.Abort)):
            typer.echo("skelpipe: aborted", err=True)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    cls=_OneLineUsageErrors,
    help="skelpipe: robot bags and human videos -> LeRobot v3 datasets of 2.5-D hand keypoints "
         "and skeleton overlays, and the Skel-WAM model that trains on them.",
    no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts are plain: "[m]" is a unit, not Rich markup
)

Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars (status lines are also suppressed).")]
Workers = Annotated[int | None, typer.Option("--workers", "-j", min=1,
                                                help="Episodes processed in parallel (processes; default: number of CPU cores).")]


def user_errors(fn: Callable) -> Callable:
    """Turn SkelpipeError into ``skelpipe: <file>: <problem>`` and exit code 2 (no traceback);
    so is an OSError (read-only folder, name too long, disk full, a folder where a file goes)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SkelpipeError as exc:
            typer.echo(f"skelpipe: error: {exc.one_line()}", err=True)
            raise typer.Exit(2) from None
        except OSError as exc:
            where = ": ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
            what = exc.strerror or exc.__class__.__name__
            typer.echo(f"skelpipe: error: {where + ': ' if where else ''}{what}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            typer.echo("skelpipe: interrupted; finished episodes are kept and a rerun resumes", err=True)
            raise typer.Exit(130) from None
    return wrapper


def names(text: str) -> tuple[str, ...]:
    """A comma-separated option (``workspace,pad_moved``) as a tuple of names."""
    return tuple(n.strip() for n in text.split(",") if n.strip())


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
def pack_cmd(dataset: Annotated[Path, typer.Argument(help="Dataset folder.")], quiet: Quiet = False) -> None:
    """Re-assemble the LeRobot v3 layout from finished episodes (atomic; every stage does this at its end)."""
    from .stages.dataset_tools import pack_dataset

    changed = pack_dataset(dataset, quiet=quiet)
    if not quiet:
        typer.echo(f"{dataset}: {'packed' if changed else 'already up to date'}", err=True)


@app.command("stats")
@user_errors
def stats_cmd(datasets: Annotated[list[Path], typer.Argument(help="One or more dataset folders (human and robot together).")],
              out: Annotated[Path, typer.Option("--out", "-o", help="Output JSON file (mean/std of u, v [unitless] and d [metres]).")],
              action_out: Annotated[Path | None, typer.Option("--action-out", help="Also write the robot datasets' action mean/std (dataset units) here, for train --action-stats.")] = None) -> None:
    """Compute the shared keypoint (and action) normalisation statistics over datasets."""
    from .stages.dataset_tools import StatsConfig, compute_stats

    s = compute_stats(StatsConfig(tuple(datasets), out, action_out))
    typer.echo(f"{out}: mean u,v,d = {tuple(round(x, 4) for x in s.mean)}, std = "
               f"{tuple(round(x, 4) for x in s.std)} over {s.count} valid points", err=True)
    if action_out is not None:
        typer.echo(f"{action_out}: action statistics of the robot datasets", err=True)


@app.command("view")
@user_errors
def view_cmd(dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
             episode: Annotated[int | None, typer.Option("--episode", "-e", min=0, help="Episode index (default: all).")] = None,
             out: Annotated[Path | None, typer.Option("-o", "--out", help="Write an .rrd file (or a folder of them) instead of spawning the viewer.")] = None,
             web: Annotated[bool, typer.Option("--web", help="Serve Rerun's web viewer on a local port instead of spawning the native viewer (no display needed); Ctrl-C stops it.")] = False,
             web_port: Annotated[int, typer.Option("--web-port", min=1, max=65535, help="Port of the web viewer (with --web).")] = 9090) -> None:
    """Open a dataset in Rerun: videos, 2-D skeletons on the camera image, 3-D keypoints, state and action."""
    from .dataset.reader import DatasetReader
    from .viz import view

    if episode is not None:
        DatasetReader(dataset).episode_row(episode)  # out of range: one line naming the valid range
    for path in view(dataset, episode, out, web=web, web_port=web_port):
        typer.echo(str(path))


@app.command("config-schema")
@user_errors
def config_schema_cmd(kind: Annotated[str, typer.Argument(help="Which config: embodiment.")]) -> None:
    """Print the JSON Schema of a config file format (point your editor's YAML plug-in at it)."""
    import json

    from .errors import BadConfig
    from .robot.embodiment import embodiment_json_schema

    if kind != "embodiment":
        raise BadConfig(None, f"config-schema: unknown config {kind!r} (known: embodiment)")
    typer.echo(json.dumps(embodiment_json_schema(), indent=2))


def _stage(module: str, entry: str) -> Callable:
    """The stage entry point ``skelpipe.stages.<module>.<entry>``, imported when the command runs."""
    def run(cfg):
        import importlib

        return getattr(importlib.import_module(f"skelpipe.stages.{module}"), entry)(cfg)
    return run


config_command(app, "ingest-robot", IngestRobotConfig, _stage("ingest_robot", "run_ingest_robot"), wrap=user_errors,
               help="Robot recordings -> 2.5-D hand keypoints (FK + camera projection), actions, state and RGB video, "
                    "one episode per recording.")


config_command(app, "lift-human", LiftHumanConfig, _stage("lift_human", "run_lift_human"), wrap=user_errors,
               help="Human video -> metric 2.5-D hand keypoints (estimator + two-stage metric fit), one episode per "
                    "clip.")


config_command(app, "render-overlay", RenderOverlayConfig, _stage("render_overlay", "run_render_overlay"),
               wrap=user_errors, help="Draw each frame's 2.5-D keypoints onto its RGB frame and add the video "
                                      "observation.images.overlay (repacked atomically).")


@app.command("synth-world")
@user_errors
def synth_world_cmd(
        out: Annotated[Path, typer.Option("--out", "-o", help="Output folder: rig.yaml, world.json, raw/ bags and clips, datasets/robot and datasets/human.")],
        rig: Annotated[Path | None, typer.Option("--rig", help="Rig file: image size, intrinsics (px) and T_base_camera (docs/benchmark-transfer.md); default: the bundled front camera.")] = None,
        embodiment: Annotated[str, typer.Option("--embodiment", "-e", help="Bundled config or YAML path; its right arm acts.")] = "fr3_xhand",
        world_seed: Annotated[int, typer.Option("--world-seed", help="Seed of every random choice (scenes, starts, noise).")] = 0,
        task: Annotated[list[str] | None, typer.Option("--task", help="reach_grasp or pick_place (repeatable; default pick_place).")] = None,
        robot_variations: Annotated[str, typer.Option("--robot-variations", help="Comma-separated variations the robot demos cover (workspace, pad_moved, platform, swapped, beyond: docs/benchmark-transfer.md).")] = "workspace",
        human_variations: Annotated[str, typer.Option("--human-variations", help="Comma-separated variations the human demos cover.")] = "workspace,pad_moved,platform,swapped,beyond",
        episodes: Annotated[int, typer.Option("--episodes", min=0, help="Robot demos per task and robot variation (count).")] = 4,
        human_episodes: Annotated[int | None, typer.Option("--human-episodes", min=0, help="Human demos per task and human variation (default: --episodes).")] = None,
        hand_size: Annotated[float, typer.Option("--hand-size", help="Human hand length in metres (bone chain wrist -> middle tip).")] = 0.18,
        no_datasets: Annotated[bool, typer.Option("--no-datasets", help="Only write the bags and clips, skip ingest-robot / lift-human / render-overlay.")] = False,
        workers: Workers = 1, quiet: Quiet = False) -> None:
    """Generate the transfer benchmark's world: robot bags and human clips of scripted demos, then the robot and human datasets with overlays through the real stages."""
    from .bench.generate import SynthWorldConfig, run_synth_world

    run_synth_world(SynthWorldConfig(out=out, rig=rig, embodiment=embodiment, world_seed=world_seed,
                         tasks=tuple(task or ("pick_place",)), robot_variations=names(robot_variations),
                         human_variations=names(human_variations), episodes=episodes, human_episodes=human_episodes,
                         hand_size_m=hand_size, datasets=not no_datasets, workers=workers, quiet=quiet))


# ---- training (skelwam_model; imported only inside these commands) --------------------------

config_command(app, "encode", EncodeConfig, _stage("encode", "run_encode"), wrap=user_errors,
               help="Encode video clips with the frozen VAE and task strings with the text encoder, once, into "
                    "content-keyed caches.")


@app.command("train-vae")
@user_errors
def train_vae_cmd(datasets: Annotated[list[Path], typer.Argument(help="Dataset folders whose videos the VAE learns.")],
                  out: Annotated[Path, typer.Option("--out", "-o", help="VAE_DIR: vae.safetensors + vae.json (use it with --vae VAE_DIR).")],
                  preset: Annotated[str, typer.Option("--preset", help="Model preset giving latent channels, image size and clip stride: tiny or small.")] = "tiny",
                  video: Annotated[list[str] | None, typer.Option("--video", help="Video feature to train on (repeat; default: observation.images.overlay and observation.images.rgb, those present).")] = None,
                  heldout: Annotated[list[Path] | None, typer.Option("--heldout", help="Dataset held out for the PSNR (repeat; default: the last episode of every dataset with >= 2 episodes).")] = None,
                  steps: Annotated[int, typer.Option("--steps", min=1, help="Optimiser steps (count).")] = 400,
                  batch_size: Annotated[int, typer.Option("--batch-size", "-b", min=1, help="5-frame windows per step.")] = 8,
                  lr: Annotated[float, typer.Option("--lr", help="AdamW learning rate (cosine decay to 0).")] = 3e-3,
                  seed: Annotated[int, typer.Option("--seed", help="Seed of the window order.")] = 0,
                  threads: Annotated[int | None, typer.Option("--threads", min=1, help="Torch intra-op threads (default 1, as train).")] = None,
                  quiet: Quiet = False) -> None:
    """Train the tiny video VAE on the datasets' overlay (and RGB) frames, streaming; prints and stores the held-out reconstruction PSNR (dB)."""
    from .stages.train_vae import VAETrainConfig, run_train_vae

    features = tuple(video) if video else VAETrainConfig.__dataclass_fields__["features"].default
    run_train_vae(VAETrainConfig(tuple(datasets), out, preset, features, tuple(heldout or ()), steps, batch_size, lr,
                       seed=seed, threads=threads or 1, quiet=quiet))


config_command(app, "train", TrainConfig, _stage("train", "run_train"), wrap=user_errors,
               help="Train Skel-WAM on skelpipe datasets (one CPU process by default; several GPUs under torchrun).")


@app.command("predict")
@user_errors
def predict_cmd(run_dir: Annotated[Path, typer.Argument(help="Training run folder.")],
                dataset: Annotated[Path, typer.Option("--dataset", "-d", help="Dataset with an overlay video.")],
                episode: Annotated[int, typer.Option("--episode", "-e", min=0, help="Episode index (0-based).")],
                frame: Annotated[int, typer.Option("--frame", "-t", min=0, help="Anchor frame t (0-based, control steps).")],
                out: Annotated[Path | None, typer.Option("-o", "--out", help="Rerun .rrd file; .npz/.json/_overlay.mp4 go beside it (default RUN/predictions/...).")] = None,
                seed: Annotated[int, typer.Option("--seed", help="Sampler noise seed.")] = 0,
                quiet: Quiet = False) -> None:
    """Sample V -> K -> A at one frame: predicted keypoints (u, v, d [m]), the action chunk (dataset units) and the decoded overlay video, logged beside ground truth to Rerun."""
    from .stages.predict import PredictConfig, run_predict

    run_predict(PredictConfig(run_dir, dataset, episode, frame, out, seed, None, quiet))


@app.command("evaluate")
@user_errors
def evaluate_cmd(run_dir: Annotated[Path, typer.Argument(help="Training run folder.")],
                 dataset: Annotated[list[Path], typer.Option("--dataset", "-d", help="Dataset to evaluate on (repeat for several).")],
                 episodes: Annotated[str | None, typer.Option("--episodes", "-e", help="Episode indices of every dataset, 0-based, e.g. 3,5-9 (default: all).")] = None,
                 anchor_stride: Annotated[int | None, typer.Option("--anchor-stride", min=1, help="Frames between evaluated anchors (default: the clip stride s).")] = None,
                 batch_size: Annotated[int, typer.Option("--batch-size", "-b", min=1, help="Anchors sampled together (the numbers do not depend on it).")] = 8,
                 seed: Annotated[int, typer.Option("--seed", help="Seed of the sampler noise (per anchor) and the bootstrap.")] = 0,
                 out: Annotated[Path | None, typer.Option("-o", "--out", help="Output folder for eval.json, eval.md, eval.png (default RUN/eval/<datasets>).")] = None,
                 rrd: Annotated[bool, typer.Option("--rrd", help="Also write Rerun recordings of the worst anchors (OUT/worst/*.rrd).")] = False,
                 worst: Annotated[int, typer.Option("--worst", min=0, help="How many worst anchors --rrd records.")] = 3,
                 threads: Annotated[int | None, typer.Option("--threads", min=1, help="Torch intra-op threads (default 1, as train).")] = None,
                 quiet: Quiet = False) -> None:
    """Open-loop evaluation: sample every anchor, compare with the recorded future (actions mm / deg / rad, keypoints px / mm, latent MSE), with bootstrap intervals over episodes."""
    from .stages.evaluate import EvaluateConfig, parse_episodes, run_evaluate

    run_evaluate(EvaluateConfig(run_dir, tuple(dataset), episodes=parse_episodes(episodes), anchor_stride=anchor_stride,
                       batch_size=batch_size, seed=seed, out=out, rrd=rrd, worst=worst, threads=threads or 1,
                       quiet=quiet))


bench_app = typer.Typer(help="Benchmarks that run the whole pipeline (docs/benchmark-transfer.md).", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


@bench_app.command("transfer")
@user_errors
def bench_transfer_cmd(
        out: Annotated[Path, typer.Option("--out", "-o", help="Output folder: world/, heldout/, stats.json, vae/, probe.json, runs/, eval/, rollouts/, results.json, table.md, transfer.png.")],
        seeds: Annotated[int | None, typer.Option("--seeds", min=1, help="Training and sampling seeds per variant (count; default 3).")] = None,
        rig: Annotated[Path | None, typer.Option("--rig", help="Rig file (as synth-world); default: the bundled camera framing the workspace.")] = None,
        embodiment: Annotated[str, typer.Option("--embodiment", "-e", help="Bundled config or YAML path; its right arm acts (default fr3_xhand_right: one FR3 + XHand).")] = "fr3_xhand_right",
        world_seed: Annotated[int, typer.Option("--world-seed", help="Seed of the world (held-out demos and rollout starts derive from it).")] = 0,
        task: Annotated[list[str] | None, typer.Option("--task", help="pick_place (default) or reach_grasp; repeat it to train one multi-task model per run over several.")] = None,
        seen: Annotated[str | None, typer.Option("--seen", help="Comma-separated variations the robot demos cover (default workspace).")] = None,
        missing: Annotated[str | None, typer.Option("--missing", help="Comma-separated robot-missing variations, human demos and evaluation only (default pad_moved,platform,swapped,beyond; beyond is reported as extrapolation).")] = None,
        robot_episodes: Annotated[int | None, typer.Option("--robot-episodes", min=1, help="Robot demos per task and seen variation (count).")] = None,
        human_episodes: Annotated[int | None, typer.Option("--human-episodes", min=1, help="Human demos per task and variation (count).")] = None,
        preset: Annotated[str | None, typer.Option("--preset", help="Model preset of every run (default tiny128: 128 px frames, 8x8 latents).")] = None,
        steps: Annotated[int | None, typer.Option("--steps", min=1, help="Training steps of every run, and of the cotrained Action Expert's stage (count).")] = None,
        rollouts: Annotated[int | None, typer.Option("--rollouts", min=1, help="Closed-loop rollouts per task, variation, policy and seed (count).")] = None,
        variants: Annotated[str | None, typer.Option("--variants", help="Comma-separated subset of joint,cotrain,cotrain_keypoints,cotrain_overlay,cotrain_rgb.")] = None,
        quick: Annotated[bool, typer.Option("--quick", help="The shorter protocol: 1 seed, robot only and cotrain, fewer demos and steps (docs/benchmark-transfer.md).")] = False,
        smoke: Annotated[bool, typer.Option("--smoke", help="The machinery only: the workspace and pad_moved, tiny steps, 1 seed, robot only and cotrain.")] = False,
        workers: Annotated[int, typer.Option("--workers", "-j", min=1, help="Parallel processes, one torch thread each.")] = 2,
        quiet: Quiet = False) -> None:
    """The human-to-robot transfer benchmark: world, one stats file and VAE, the block probe, every variant x seed trained, open-loop rows with baselines, closed-loop SR / PSR with the sanity and oracle-keypoint rows, preconditions and the claim table."""
    from .bench.protocol import TransferConfig, run_transfer

    given = dict(seeds=seeds, rig=rig, embodiment=embodiment, world_seed=world_seed,
                 tasks=tuple(task) if task else None, seen=names(seen) if seen else None,
                 missing=names(missing) if missing else None, robot_episodes=robot_episodes,
                 human_episodes=human_episodes, preset=preset, steps=steps, rollouts=rollouts,
                 variants=names(variants) if variants else None, workers=workers, quiet=quiet)
    kw = {k: v for k, v in given.items() if v is not None}
    if smoke and quick:
        raise typer.BadParameter("give --smoke or --quick, not both")
    make = TransferConfig.smoke_config if smoke else TransferConfig.quick_config if quick else TransferConfig
    run_transfer(make(out=out, **kw))


@bench_app.command("view-rollout")
@user_errors
def bench_view_rollout_cmd(
        out: Annotated[Path, typer.Argument(help="A `skelpipe bench transfer` output folder.")],
        policy: Annotated[str, typer.Option("--policy", help="A variant (joint, cotrain, ...), <variant>_oracle_kp, or oracle / wrong_goal / replay / random.")] = "cotrain",
        seed: Annotated[int, typer.Option("--seed", help="Training seed of the run.")] = 0,
        task: Annotated[str | None, typer.Option("--task", help="The task (default: the protocol's first).")] = None,
        variation: Annotated[str, typer.Option("--variation", help="The variation (e.g. a robot-missing one).")] = "pad_moved",
        index: Annotated[int, typer.Option("--index", min=0, help="Rollout index (initial state) within the variation.")] = 0,
        rrd: Annotated[Path | None, typer.Option("-o", "--rrd", help="Output .rrd (default OUT/rrd/<policy>-s<seed>-<task>-<variation>-<index>.rrd).")] = None) -> None:
    """Rerun one closed-loop rollout of the transfer benchmark into a Rerun recording: camera frames, observed and predicted keypoints, block height."""
    import json as _json

    from .bench.protocol import TransferConfig
    from .bench.record import record_rollout
    from .errors import BadInput

    results = out / "results.json"
    if not results.is_file():
        raise BadInput(out, "is not a finished `skelpipe bench transfer` folder (no results.json)")
    cfg = TransferConfig.from_json(_json.loads(results.read_text())["config"], out)
    task = task or cfg.tasks[0]
    if task not in cfg.tasks or variation not in cfg.variations:
        raise BadInput(out, f"has no rollouts of task {task!r}, variation {variation!r}; it has tasks "
                            f"{', '.join(cfg.tasks)} and variations {', '.join(cfg.variations)}")
    path = rrd or out / "rrd" / f"{policy}-s{seed}-{task}-{variation}-{index}.rrd"
    info = record_rollout(cfg, policy, seed, task, variation, index, path)
    typer.echo(f"{path}: success {info['success']}, {info['steps']} steps, stages {info['stages']}", err=True)


@app.command("demo")
@user_errors
def demo_cmd(out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the demo datasets and .rrd files.")] = Path("demo_out"),
             workers: Workers = None, quiet: Quiet = False) -> None:
    """Run the pipeline end-to-end on bundled fixtures (bag -> robot dataset, clip -> human dataset, overlays, training)."""
    from .stages.demo import DemoConfig, run_demo

    run_demo(DemoConfig(out, workers, quiet))


def main() -> None:  # pragma: no cover - console entry
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
