"""``skelpipe encode``: fill a dataset's content-keyed caches of VAE latents and text embeddings.

Training does this implicitly for whatever is missing; running it ahead (e.g. once on a GPU
machine) means training only reads caches. The keys depend on the video bytes (the overlay, or
the raw RGB for ``--condition keypoints|rgb``), the VAE
weights, the preset's clip geometry and the anchor stride, so an ``encode`` with the same
options as ``train`` produces exactly the entries training looks up.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from skelwam_model.presets import load_preset

from ..dataset import OVERLAY_FEATURE, DatasetReader
from ..errors import BadConfig, BadDataset
from ..progress import echo, progress_bar


@dataclass(frozen=True)
class EncodeConfig:
    """datasets: skelpipe dataset folders with an overlay video. preset: the model preset whose clip
    geometry (frames, stride, image size) is encoded. vae: "tiny" or a local Wan2.2 VAE folder.
    text_embeddings: precomputed umT5 safetensors (default: the hash encoder). anchor_stride: every
    n-th frame is a clip anchor. cache_dir: shared cache folder (default DATASET/.skelpipe/cache).
    condition: the training condition whose video is encoded (skeleton/overlay: the overlay video,
    keypoints/rgb: the raw RGB video)."""

    datasets: tuple[Path, ...]
    preset: str = "tiny"
    vae: str = "tiny"
    text_embeddings: Path | None = None
    latent_dtype: str = "float32"
    anchor_stride: int = 1
    cache_dir: Path | None = None
    device: str | None = None
    quiet: bool = False
    condition: str = "skeleton"


def run_encode(cfg: EncodeConfig) -> list:
    """Encode every missing episode / prompt; returns one EncodeReport per dataset."""
    import torch

    from skelwam_model.data.cache import EncoderSpec, encode_datasets
    from skelwam_model.modeling.config import Condition
    from skelwam_model.presets import PRESETS

    if not cfg.datasets:
        raise BadConfig(None, "datasets: give at least one dataset")
    if cfg.preset not in PRESETS:
        raise BadConfig(None, f"preset: one of {', '.join(PRESETS)}, got {cfg.preset!r}")
    if cfg.anchor_stride < 1:
        raise BadConfig(None, "anchor-stride: must be >= 1")
    try:
        video = Condition(cfg.condition).video_feature
    except ValueError:
        raise BadConfig(None, f"condition: one of {', '.join(c.value for c in Condition)}, "
                              f"got {cfg.condition!r}") from None
    for d in cfg.datasets:  # fail before any work: missing, foreign, other version, no video
        if video not in DatasetReader(d).video_keys:
            hint = f"; run `skelpipe render-overlay {d}` first" if video == OVERLAY_FEATURE else ""
            raise BadDataset(d, f"has no video {video!r}{hint}")
    model_cfg = load_preset(cfg.preset)
    spec = EncoderSpec(cfg.vae, 0, cfg.text_embeddings, cfg.latent_dtype)
    device = cfg.device or ("cuda" if torch.cuda.is_available() else "cpu")
    v = model_cfg.video
    with progress_bar(cfg.quiet) as bar:
        task = bar.add_task("encode", total=None)
        reports = encode_datasets(list(cfg.datasets), model_cfg.clip, v.latent_channels, v.text_dim, v.text_len,
                                  spec, cfg.anchor_stride, cfg.cache_dir, device, progress=lambda: bar.advance(task),
                                  video_key=video)
    for r in reports:
        echo(f"{r.dataset}: {r.encoded} of {r.episodes} episodes encoded ({r.episodes - r.encoded} cached), "
             f"{r.prompts} new prompts -> {r.cache_dir}", cfg.quiet)
    return reports
