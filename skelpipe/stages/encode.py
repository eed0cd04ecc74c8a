"""``skelpipe encode``: fill a dataset's content-keyed caches of VAE latents and text embeddings.

Training does this implicitly for whatever is missing; running it ahead (e.g. once on a GPU
machine) means training only reads caches. The keys depend on the video bytes (the overlay, or
the raw RGB for ``--condition keypoints|rgb``), the VAE
weights, the preset's clip geometry and the anchor stride, so an ``encode`` with the same
options as ``train`` produces exactly the entries training looks up.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from skelwam_model.presets import load_preset

from ..dataset import OVERLAY_FEATURE, DatasetReader
from ..errors import BadDataset
from ..execution import run_stage
from ..execution.work import StageWork
from ..progress import echo
from .configs import EncodeConfig


@dataclass(frozen=True)
class _Encoding:
    """What every episode of one dataset is encoded with (picklable: sent to the workers)."""

    dataset: Path
    preset: str
    spec: object            # skelwam_model.data.cache.EncoderSpec
    anchor_stride: int
    cache_dir: Path
    video_key: str
    device: str


@dataclass(frozen=True)
class _EpisodeItem:
    key: str                # episode-<index>
    identity: str           # the latent file's name: video bytes, VAE, clip geometry
    episode: int


def run_encode(cfg: EncodeConfig) -> list:
    """Encode every missing episode / prompt; returns one EncodeReport per dataset."""
    import torch

    from skelwam_model.data.cache import EncodeReport, EncoderSpec, cache_dir_for
    from skelwam_model.modeling.config import Condition

    video = Condition(cfg.condition).video_feature
    for d in cfg.datasets:  # fail before any work: missing, foreign, other version, no video
        if video not in DatasetReader(d).video_keys:
            hint = f"; run `skelpipe render-overlay {d}` first" if video == OVERLAY_FEATURE else ""
            raise BadDataset(d, f"has no video {video!r}{hint}")
    spec = EncoderSpec(cfg.vae, 0, cfg.text_embeddings, cfg.latent_dtype)
    device = cfg.device or ("cuda" if torch.cuda.is_available() else "cpu")
    reports = []
    for d in cfg.datasets:
        enc = _Encoding(Path(d), cfg.preset, spec, cfg.anchor_stride, cache_dir_for(d, cfg.cache_dir), video, device)
        cache = _cache(enc)
        items = tuple(_EpisodeItem(f"episode-{ep:06d}", cache.latent_path(ep).stem, ep)
                      for ep in range(cache.reader.num_episodes))
        prompts = cache.missing_prompts()
        work = StageWork("encode", str(d), items, functools.partial(_encode_episode, enc=enc),
                         functools.partial(_is_encoded, enc=enc), functools.partial(_encode_prompts, enc=enc),
                         pack=False, initializer=_one_thread, gpus=int(device.startswith("cuda")))
        run = run_stage(work, cfg.executor, shard=cfg.shard, workers=cfg.workers, quiet=cfg.quiet)
        r = EncodeReport(Path(d), len(items), run.made, len(prompts), cache.root)
        reports.append(r)
        echo(f"{r.dataset}: {r.encoded} of {r.episodes} episodes encoded ({r.episodes - r.encoded} cached), "
             f"{r.prompts} new prompts -> {r.cache_dir}", cfg.quiet or run.submitted)
    return reports


# ---- one process's encoders (workers build their own once) -------------------------------------

@functools.cache
def _encoders(enc: _Encoding):
    """(VAE on the device, its identity, text encoder, its identity) for ``enc`` (built once per
    process)."""
    from skelwam_model.data.cache import build_text_encoder, vae_on_device

    v = load_preset(enc.preset).video
    return (*vae_on_device(enc.spec, v.latent_channels, enc.device),
            *build_text_encoder(enc.spec, v.text_dim, v.text_len))


@functools.cache
def _cache(enc: _Encoding):
    """The dataset's cache for ``enc`` (one per process)."""
    from skelwam_model.data.cache import DatasetCache

    _, vae_id, _, text_id = _encoders(enc)
    return DatasetCache(enc.dataset, load_preset(enc.preset).clip, vae_id, text_id, enc.anchor_stride,
                        enc.spec.latent_dtype, enc.cache_dir, enc.video_key)


def _one_thread() -> None:
    """A pool worker's torch uses one thread (the workers are the parallelism)."""
    import torch

    torch.set_num_threads(1)


def _latent_file(item: _EpisodeItem, enc: _Encoding) -> Path:
    """The episode's cache entry (its name is the item's identity, computed once by the driver)."""
    return enc.cache_dir / "latents" / f"{item.identity}.safetensors"


def _encode_episode(root: str, item: _EpisodeItem, enc: _Encoding) -> dict:
    _cache(enc).encode_episode(_encoders(enc)[0], item.episode, path=_latent_file(item, enc))
    return {"episode": item.episode}


def _is_encoded(ds, item: _EpisodeItem, enc: _Encoding) -> bool:
    return _latent_file(item, enc).is_file()


def _encode_prompts(ds, enc: _Encoding) -> None:
    cache = _cache(enc)
    cache.encode_prompts(_encoders(enc)[2], cache.missing_prompts())
