"""The ``skelpipe`` command line: every command is a stage config (its fields are the options,
:mod:`skelpipe.commands`) wired to the stage's entry point, imported when the command runs.

Every command maps user errors (SkelpipeError) to one line on stderr and exit code 2.
"""

from __future__ import annotations

import sys

import typer

from skelwam_model.inference.config import EvaluateConfig, PredictConfig
from skelwam_model.training.config import TrainConfig, VAETrainConfig

from .bench.configs import SynthWorldConfig, TransferConfig, ViewRolloutConfig
from .commands import OneLineUsageErrors, config_command, user_errors
from .stages.configs import (
    ConfigSchemaConfig,
    DemoConfig,
    EncodeConfig,
    IngestRobotConfig,
    LiftHumanConfig,
    PackConfig,
    PushConfig,
    RenderOverlayConfig,
    StatsConfig,
    ValidateConfig,
    ViewConfig,
)

app = typer.Typer(
    cls=OneLineUsageErrors,
    help="skelpipe: robot bags and human videos -> LeRobot v3 datasets of 2.5-D hand keypoints "
         "and skeleton overlays, and the Skel-WAM model that trains on them.",
    no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts are plain: "[m]" is a unit, not Rich markup
)
bench_app = typer.Typer(help="Benchmarks that run the whole pipeline (docs/benchmark-transfer.md).", no_args_is_help=True)
app.add_typer(bench_app, name="bench")

#: (typer app, command, config, entry point "module:function", help)
COMMANDS = [
    # ---- dataset tools
    (app, "validate", ValidateConfig, "skelpipe.stages.dataset_tools:run_validate",
     "Check a dataset against every LeRobot v3.0 rule: exit 0 if valid, else one line per violation and exit 1."),
    (app, "pack", PackConfig, "skelpipe.stages.dataset_tools:run_pack",
     "Re-assemble the LeRobot v3 layout from finished episodes (atomic; every stage does this at its end)."),
    (app, "stats", StatsConfig, "skelpipe.stages.dataset_tools:run_stats",
     "Compute the shared keypoint (and action) normalisation statistics over datasets."),
    (app, "view", ViewConfig, "skelpipe.stages.dataset_tools:run_view",
     "Open a dataset in Rerun: videos, 2-D skeletons on the camera image, 3-D keypoints, state and action."),
    (app, "push", PushConfig, "skelpipe.stages.push:run_push",
     "Publish a packed dataset to a Hugging Face Hub dataset repository (validated first; resumable: rerun after a "
     "failure). The token comes from `hf auth login` or HF_TOKEN, never an option."),
    (app, "config-schema", ConfigSchemaConfig, "skelpipe.stages.dataset_tools:run_config_schema",
     "Print the JSON Schema of a config file format (point your editor's YAML plug-in at it)."),
    # ---- the per-episode stages
    (app, "ingest-robot", IngestRobotConfig, "skelpipe.stages.ingest_robot:run_ingest_robot",
     "Robot recordings -> 2.5-D hand keypoints (FK + camera projection), actions, state and RGB video, one episode "
     "per recording."),
    (app, "lift-human", LiftHumanConfig, "skelpipe.stages.lift_human:run_lift_human",
     "Human video -> metric 2.5-D hand keypoints (estimator + two-stage metric fit), one episode per clip."),
    (app, "render-overlay", RenderOverlayConfig, "skelpipe.stages.render_overlay:run_render_overlay",
     "Draw each frame's 2.5-D keypoints onto its RGB frame and add the video observation.images.overlay (repacked "
     "atomically)."),
    (app, "synth-world", SynthWorldConfig, "skelpipe.bench.generate:run_synth_world",
     "Generate the transfer benchmark's world: robot bags and human clips of scripted demos, then the robot and "
     "human datasets with overlays through the real stages."),
    # ---- training and inference (skelwam_model, imported only when these commands run)
    (app, "encode", EncodeConfig, "skelpipe.stages.encode:run_encode",
     "Encode video clips with the frozen VAE and task strings with the text encoder, once, into content-keyed "
     "caches."),
    (app, "train-vae", VAETrainConfig, "skelpipe.stages.train_vae:run_train_vae",
     "Train the tiny video VAE on the datasets' overlay (and RGB) frames, streaming; prints and stores the held-out "
     "reconstruction PSNR (dB)."),
    (app, "train", TrainConfig, "skelpipe.stages.train:run_train",
     "Train Skel-WAM on skelpipe datasets (one CPU process by default; several GPUs under torchrun)."),
    (app, "predict", PredictConfig, "skelpipe.stages.predict:run_predict",
     "Sample V -> K -> A at one frame: predicted keypoints (u, v, d [m]), the action chunk (dataset units) and the "
     "decoded overlay video, logged beside ground truth to Rerun."),
    (app, "evaluate", EvaluateConfig, "skelpipe.stages.evaluate:run_evaluate",
     "Open-loop evaluation: sample every anchor, compare with the recorded future (actions mm / deg / rad, "
     "keypoints px / mm, latent MSE), with bootstrap intervals over episodes."),
    (app, "demo", DemoConfig, "skelpipe.stages.demo:run_demo",
     "Run the pipeline end-to-end on bundled fixtures (bag -> robot dataset, clip -> human dataset, overlays, "
     "training)."),
    # ---- benchmarks
    (bench_app, "transfer", TransferConfig, "skelpipe.bench.protocol:run_transfer",
     "The human-to-robot transfer benchmark: world, one stats file and VAE, the block probe, every variant x seed "
     "trained, open-loop rows with baselines, closed-loop SR / PSR with the sanity and oracle-keypoint rows, "
     "preconditions and the claim table."),
    (bench_app, "view-rollout", ViewRolloutConfig, "skelpipe.bench.record:run_view_rollout",
     "Rerun one closed-loop rollout of the transfer benchmark into a Rerun recording: camera frames, observed and "
     "predicted keypoints, block height."),
]

for typer_app, name, config, entry, text in COMMANDS:
    config_command(typer_app, name, config, entry, help=text, wrap=user_errors)


def main() -> None:  # pragma: no cover - console entry
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
