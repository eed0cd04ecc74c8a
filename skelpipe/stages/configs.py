"""Every per-episode stage's config: frozen pydantic models whose fields are the command line
(:mod:`skelpipe.config`; :mod:`skelpipe.commands` builds the typer commands from them).

Kept light (pydantic and a few constants; the heavy modules are imported where a validator
needs them) so that ``skelpipe --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import field_validator, model_validator

from ..config import StageConfig, option
from ..execution.options import ExecutorOptions, shard_value
from ..video import VideoSettings

WORKERS_HELP = "Episodes processed in parallel (processes; default: number of CPU cores)."
QUIET_HELP = "No progress bars (status lines are also suppressed)."


class RenderOverlayConfig(StageConfig):
    """Options of ``skelpipe render-overlay`` (units in each field's help)."""

    dataset: Path = option(help="Dataset folder (robot or human).", argument=True)
    width: int = option(384, "Overlay width in pixels (even).", cli=False)
    height: int = option(384, "Overlay height in pixels (even).", cli=False)
    style: str = option("default", "Drawing style: default, thin, bold or joints (markers only).")
    frame_transform: str = option("resize", "How stored frames reach the overlay size: resize (whole frame) or "
                                            "centre_crop.")
    workers: int | None = option(None, WORKERS_HELP, short="-j", ge=1)
    force: bool = option(False, "Re-render episodes whose overlay is already up to date.")
    quiet: bool = option(False, QUIET_HELP, short="-q")
    executor: ExecutorOptions | None = option(None, "Where the episodes run (docs/scaling.md).", shared=("workers",))
    shard: tuple[int, int] | None = option(None, "I/N: render episodes I, I+N, ... of a shared dataset, without "
                                                 "packing (see docs/scaling.md).", cli_type="str")
    size: int | None = option(None, "Overlay width and height in pixels (even; default 384, the model's input).")

    @model_validator(mode="before")
    @classmethod
    def _square(cls, values: Any) -> Any:
        size = values.get("size") if isinstance(values, dict) else None
        if size is not None:
            if not isinstance(size, int) or size <= 0 or size % 2:
                raise ValueError(f"size: must be a positive even number of pixels (yuv420p video), got {size}")
            values = values | {"width": size, "height": size}
        return values

    @field_validator("width", "height")
    @classmethod
    def _even(cls, value: int) -> int:
        if value <= 0 or value % 2:
            raise ValueError(f"must be a positive even number of pixels (yuv420p video), got {value}")
        return value

    @field_validator("frame_transform")
    @classmethod
    def _transform(cls, value: str) -> str:
        from ..overlay import FRAME_TRANSFORM_MODES

        if value not in FRAME_TRANSFORM_MODES:
            raise ValueError(f"must be one of {', '.join(FRAME_TRANSFORM_MODES)}, got {value!r}")
        return value

    @field_validator("style")
    @classmethod
    def _style(cls, value: str) -> str:
        from ..overlay import STYLES

        if value not in STYLES:
            raise ValueError(f"unknown style {value!r}; known: {', '.join(sorted(STYLES))}")
        return value

    _shard = field_validator("shard", mode="before")(shard_value)

    def checked_style(self):
        """The style preset (:class:`skelpipe.overlay.OverlayStyle`)."""
        from ..overlay import STYLES

        return STYLES[self.style]


class IngestRobotConfig(StageConfig):
    """Options of ``skelpipe ingest-robot`` (units in each field's help)."""

    bags: tuple[Path, ...] = option(help="Recordings, one episode each: rosbag2 folders (mcap or sqlite3 storage), "
                                         ".mcap files (ROS 2 CDR or JSON), ROS 1 .bag files.", argument=True)
    embodiment: str = option(help="Bundled config (fr3_xhand, fr3_inspire, fr3_allegro, fr3_shadow) or a YAML path "
                                  "(docs/embodiment.md).", short="-e")
    out: Path = option(help="Dataset folder: created, or appended to when its schema matches.", short="-o")
    task: str = option("", "Language instruction stored with every episode.")
    overrides: tuple[str, ...] = option((), "Override a config key, KEY=VALUE (dotted key, YAML value; units as in the "
                                            "config); repeatable, e.g. --set hands.right.urdf=/opt/xhand_right.urdf.",
                                        flag="--set")
    fps: int | None = option(None, "Dataset frame rate in frames/s (default: one over the median camera-stamp "
                                   "spacing of all recordings, rounded).", ge=1)
    workers: int | None = option(None, WORKERS_HELP, short="-j", ge=1)
    chunk_frames: int = option(64, "Frames per batched FK call.", cli=False, ge=1)
    video: VideoSettings = option(VideoSettings(), "Video codec of the dataset: h264 (default; plays in Rerun) or av1.",
                                  flag="--codec", cli_type="str")
    quiet: bool = option(False, QUIET_HELP, short="-q")
    shard: tuple[int, int] | None = option(None, "I/N: process recordings I, I+N, ... of a shared dataset, without "
                                                 "packing (see docs/scaling.md).", cli_type="str")
    allow_damaged: bool = option(False, "Convert the readable part of a damaged recording (a warning and a count in "
                                        "the sync report) instead of failing.")
    executor: ExecutorOptions | None = option(None, "Where the episodes run (docs/scaling.md).", shared=("workers",))

    _shard = field_validator("shard", mode="before")(shard_value)

    @field_validator("bags")
    @classmethod
    def _some(cls, value: tuple[Path, ...]) -> tuple[Path, ...]:
        if not value:
            raise ValueError("give at least one recording")
        return value

    @field_validator("video", mode="before")
    @classmethod
    def _codec(cls, value: Any) -> Any:
        if isinstance(value, str):
            if value not in ("h264", "av1"):
                raise ValueError(f"--codec must be h264 or av1, got {value!r}")
            return VideoSettings.av1() if value == "av1" else VideoSettings()
        return value


class EncodeConfig(StageConfig):
    """Options of ``skelpipe encode`` (units in each field's help)."""

    datasets: tuple[Path, ...] = option(help="Dataset folders with an overlay video.", argument=True)
    preset: str = option("tiny", "Model preset whose clip geometry is encoded: tiny, tiny128, small, paper_real, "
                                 "paper_sim.")
    vae: str = option("tiny", "'tiny' (built-in conv VAE, seeded), a `skelpipe train-vae` folder (the trained tiny "
                              "VAE) or a local Wan2.2 VAE folder (needs the 'wan' extra).")
    text_embeddings: Path | None = option(None, "Precomputed umT5 embeddings (.safetensors); default: deterministic "
                                                "hash encoder.")
    latent_dtype: str = option("float32", "Storage dtype of cached latents: float32, bfloat16, float16.")
    anchor_stride: int = option(1, "Every n-th frame is a clip anchor (frames).", ge=1)
    cache_dir: Path | None = option(None, "Shared cache folder (default: DATASET/.skelpipe/cache).")
    device: str | None = option(None, "Torch device of the VAE (default: cuda when available, else cpu).")
    quiet: bool = option(False, QUIET_HELP, short="-q")
    condition: str = option("skeleton", "The training condition whose video is encoded: skeleton/overlay (overlay "
                                        "video) or keypoints/rgb (raw RGB video).")
    workers: int | None = option(1, "Episodes encoded at once (processes with one torch thread each; default 1: this "
                                    "process, torch's own thread count).", short="-j", ge=1)
    executor: ExecutorOptions | None = option(None, "Where the episodes run (docs/scaling.md).", shared=("workers",))
    shard: tuple[int, int] | None = option(None, "I/N: encode episodes I, I+N, ... of each dataset (see "
                                                 "docs/scaling.md).", cli_type="str")

    _shard = field_validator("shard", mode="before")(shard_value)

    @field_validator("datasets")
    @classmethod
    def _some(cls, value: tuple[Path, ...]) -> tuple[Path, ...]:
        if not value:
            raise ValueError("give at least one dataset")
        return value

    @field_validator("preset")
    @classmethod
    def _preset(cls, value: str) -> str:
        from skelwam_model.presets import PRESETS

        if value not in PRESETS:
            raise ValueError(f"one of {', '.join(PRESETS)}, got {value!r}")
        return value

    @field_validator("condition")
    @classmethod
    def _condition(cls, value: str) -> str:
        from skelwam_model.modeling.config import Condition

        if value not in {c.value for c in Condition}:
            raise ValueError(f"one of {', '.join(c.value for c in Condition)}, got {value!r}")
        return value


__all__ = ["EncodeConfig", "IngestRobotConfig", "RenderOverlayConfig"]
