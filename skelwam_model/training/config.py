"""``skelpipe train``'s config (light: no torch, so the command line is built from it quickly).
Every field is a command-line option (skelpipe.config); ``--config FILE.yaml`` loads them from a
file, flags winning."""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path
from typing import Any, ClassVar

from pydantic import ValidationInfo, field_validator, model_validator

from skelpipe.config import QUIET_HELP, StageConfig, not_empty, one_of, option
from skelpipe.dataset.schema import OVERLAY_FEATURE, RGB_FEATURE

from ..data.encoders import EncoderSpec
from ..modeling.config import DEFAULT_THREADS, Condition, LossWeighting


class TrainingMode(enum.Enum):
    JOINT = "joint"      # robot only, all experts together
    COTRAIN = "cotrain"  # MoT on robot + human, then the Action Expert on robot
    ACTION = "action"    # the Action Expert alone, on the MoT of --init


class Parallel(enum.Enum):
    AUTO = "auto"   # FSDP for the paper presets under torchrun, DDP otherwise
    DDP = "ddp"
    FSDP = "fsdp"


def _enum_value(kind: type[enum.Enum], value: Any) -> Any:
    """``value`` as a member of ``kind`` (None stays None)."""
    if value is None or isinstance(value, kind):
        return value
    return kind(one_of(value, [k.value for k in kind]))


class TrainConfig(StageConfig):
    """Options of ``skelpipe train`` (units in each field's help). ``identity_json``: what a
    resumed run must match (threads, loader workers, checkpoints and output are not part of it)."""

    on_interrupt: ClassVar[str] = "the checkpoints written so far are kept; rerun with --resume to continue"

    config_flag: ClassVar[str | None] = "--config"
    config_name: ClassVar[str] = "train"
    config_help: ClassVar[str] = "train options (keys: the field names, e.g. steps, batch_size, lr)"

    robot: tuple[Path, ...] = option(help="Robot dataset (repeat for several).", cli_type="paths")
    out: Path = option(help="Run folder (checkpoints, metrics.jsonl, loss_curves.png).", short="-o")
    human: tuple[Path, ...] = option((), "Human dataset (repeat; cotrain only).", cli_type="paths")
    preset: str = option("tiny", "tiny, tiny128, small, paper_real or paper_sim.")
    mode: TrainingMode | None = option(None, "joint (robot only: L_V + 2 L_K + 2 L_a), cotrain (MoT on robot+human, "
                                             "then the Action Expert on robot) or action (the Action Expert alone on "
                                             "the MoT of --init RUN_DIR); default: cotrain when --human is given, "
                                             "else joint.", cli_type="str")
    steps: int = option(1000, "Optimiser steps of the joint / MoT stage (count).", ge=1)
    action_steps: int | None = option(None, "Action-Expert steps of cotrain (count; default: --steps).", ge=1)
    ratio: tuple[int, int] = option((2, 1), "Robot:human clips in the cotrain MoT stage (counts; default 2:1).",
                                    cli_type="str")
    batch_size: int = option(4, "Clips per step and process.", short="-b", ge=1)
    lr: float = option(1e-4, "Peak learning rate (AdamW 0.9/0.95, cosine with warm-up).", gt=0)
    weight_decay: float = option(1e-2, "AdamW weight decay.", cli=False)
    warmup: float = option(0.05, "Warm-up fraction of each stage (0-1).")
    grad_clip: float = option(1.0, "Gradient norm clip.", cli=False)
    seed: int = option(0, "Seed of initialisation, sampling and noise.")
    anchor_stride: int = option(1, "Every n-th frame is a clip anchor (frames).", ge=1)
    checkpoint_every: int = option(500, "Steps between checkpoints.", ge=1)
    resume: bool = option(False, "Continue the run in --out exactly from its latest checkpoint.")
    stop_after: int | None = option(None, "Stop after this global step (resumable), e.g. for time-limited jobs.",
                                    ge=1)
    workers: int = option(0, "Clip-loader processes (0: in-process).", flag="--loader-workers", ge=0)
    encoders: EncoderSpec = option(EncoderSpec(), "The frozen encoders.")
    cache_dir: Path | None = option(None, "Shared cache folder (default: DATASET/.skelpipe/cache).")
    parallel: Parallel = option(Parallel.AUTO, "Under torchrun: auto (the default: FSDP for paper presets, else DDP), ddp or fsdp.",
                                cli_type="str")
    gradient_checkpointing: bool = option(False, "Recompute activations in backward (less memory).")
    condition: Condition = option(Condition.SKELETON, "skeleton (overlay video + keypoints), keypoints (RGB video + "
                                                      "keypoints: w/o overlay), overlay (overlay video, no keypoints), "
                                                      "rgb (RGB video, no keypoints: w/o both); default skeleton.",
                                  cli_type="str")
    init: str | None = option(None, "Start from wan2.2=DIR (a local Wan2.2-TI2V-5B DiT folder, original or diffusers "
                                    "names) or from RUN_DIR (another run's MoT).")
    stats: Path | None = option(None, "Keypoint statistics JSON from `skelpipe stats` (default: computed over every "
                                      "dataset given).")
    action_stats: Path | None = option(None, "Action statistics JSON (a run's action_stats.json; default: computed "
                                             "over the robot datasets).")
    threads: int = option(DEFAULT_THREADS, "Torch intra-op threads (default 1: fastest on a 2-core machine, see "
                                           "docs/benchmarks.md).", ge=1)
    flow_weighting: LossWeighting | None = option(None, "Loss weight omega(tau) of the keypoint and action flows: bump "
                                                        "(Fast-WAM's, 0 at tau = 0 and 1) or uniform (default: the "
                                                        "preset's).", cli_type="str")
    quiet: bool = option(False, "No progress bars (status lines are also suppressed).", short="-q")

    @field_validator("mode", "parallel", "condition", "flow_weighting", mode="before")
    @classmethod
    def _enums(cls, value: Any, info: ValidationInfo) -> Any:
        kinds = {"mode": TrainingMode, "parallel": Parallel, "condition": Condition, "flow_weighting": LossWeighting}
        return _enum_value(kinds[info.field_name], value)

    @field_validator("ratio", mode="before")
    @classmethod
    def _ratio(cls, value: Any) -> Any:
        try:
            parts = tuple(int(x) for x in (value.split(":") if isinstance(value, str) else value))
        except (TypeError, ValueError):
            raise ValueError(f"expected ROBOT:HUMAN like 2:1, got {value!r}") from None
        if len(parts) != 2 or min(parts) < 0 or sum(parts) <= 0:
            raise ValueError(f"two non-negative parts, e.g. 2:1, got {value!r}")
        return parts

    _robot = field_validator("robot")(not_empty("robot dataset"))

    @field_validator("preset")
    @classmethod
    def _preset(cls, value: str) -> str:
        from ..presets import PRESETS

        return one_of(value, PRESETS)

    @field_validator("warmup")
    @classmethod
    def _warmup(cls, value: float) -> float:
        if not 0 <= value < 1:
            raise ValueError("a fraction in [0, 1)")
        return value

    @model_validator(mode="before")
    @classmethod
    def _default_mode(cls, values: Any) -> Any:
        """No mode: cotrain when human datasets are given, else joint."""
        if isinstance(values, dict) and values.get("mode") is None:
            values = values | {"mode": TrainingMode.COTRAIN if values.get("human") else TrainingMode.JOINT}
        return values

    @model_validator(mode="after")
    def _mode_and_data(self) -> TrainConfig:
        if self.mode is TrainingMode.ACTION and self.init is None:
            raise ValueError("init: --mode action trains only the Action Expert; give the MoT with --init RUN_DIR")
        if self.mode is not TrainingMode.COTRAIN and self.human:
            raise ValueError(f"human: {self.mode.value} mode trains on robot clips only; use --mode cotrain to train "
                             "with human datasets")
        if self.mode is TrainingMode.COTRAIN and not self.human:
            raise ValueError("human: cotrain mode needs at least one human dataset")
        return self

    def identity_json(self) -> dict:
        """Everything that changes the result (what a resumed run must match)."""
        obj = to_json(self)
        for k in ("out", "resume", "stop_after", "workers", "checkpoint_every", "threads", "quiet"):
            obj.pop(k)
        return obj


class VAETrainConfig(StageConfig):
    """Options of ``skelpipe train-vae`` (units in each field's help). window_stride: frames
    between window starts; shuffle_buffer: windows held for shuffling; heldout_windows: at most
    this many held-out windows per episode and video."""

    datasets: tuple[Path, ...] = option(help="Dataset folders whose videos the VAE learns.", argument=True)
    out: Path = option(help="VAE_DIR: vae.safetensors + vae.json (use it with --vae VAE_DIR).", short="-o")
    preset: str = option("tiny", "Model preset giving latent channels, image size and clip stride: tiny or small.")
    features: tuple[str, ...] = option((OVERLAY_FEATURE, RGB_FEATURE), "Video feature to train on (repeat; those a dataset "
                                       "has).", flag="--video",
                                       cli_type="strs")
    heldout: tuple[Path, ...] = option((), "Dataset held out for the PSNR (repeat; default: the last episode of every "
                                           "dataset with >= 2 episodes).", cli_type="paths")
    steps: int = option(400, "Optimiser steps (count).", ge=1)
    batch_size: int = option(8, "5-frame windows per step.", short="-b", ge=1)
    lr: float = option(3e-3, "AdamW learning rate (cosine decay to 0).", gt=0)
    latent_weight: float = option(0.01, "Weight of the latent regulariser.", cli=False)
    window_stride: int = option(2, "Frames between window starts.", cli=False, ge=1)
    shuffle_buffer: int = option(64, "Windows held for shuffling.", cli=False)
    heldout_windows: int = option(16, "Held-out windows per episode and video (at most).", cli=False)
    seed: int = option(0, "Seed of the window order.")
    threads: int = option(DEFAULT_THREADS, "Torch intra-op threads (default 1, as train).", ge=1)
    quiet: bool = option(False, QUIET_HELP, short="-q")

    _some = field_validator("datasets")(not_empty("dataset"))
    _video = field_validator("features")(not_empty("video feature"))

    @model_validator(mode="after")
    def _buffer(self) -> VAETrainConfig:
        if self.shuffle_buffer < self.batch_size:
            raise ValueError("shuffle-buffer: must be >= batch-size")
        return self


# ---- JSON of configs ------------------------------------------------------------------------

def to_json(x: Any) -> Any:
    """JSON of a config: dataclasses and pydantic configs field by field, in declaration order."""
    if dataclasses.is_dataclass(x):
        return {f.name: to_json(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, StageConfig):
        return {name: to_json(getattr(x, name)) for name in type(x).model_fields}
    if isinstance(x, enum.Enum):
        return x.value
    if isinstance(x, (tuple, list)):
        return [to_json(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    return x


__all__ = ["Parallel", "TrainConfig", "TrainingMode", "VAETrainConfig", "to_json"]
