"""Train the tiny video VAE (:class:`skelwam_model.weights.vae.TinyVideoVAE`) on datasets' video frames.

At CPU scale the seeded tiny VAE is a random projection (its decodes are flat grey); training it
makes the video latents carry the overlay. Training windows are 5-frame clips at the preset's
clip stride ``s`` (``a, a + s, .., a + 4 s``; two latent frames: the causal first frame and one
4-frame group), resized to the preset's image size. Frames are streamed episode by episode
through a bounded shuffle buffer, so memory does not grow with episode length.

Loss: pixel MSE in [-1, 1] plus a small penalty keeping each latent channel near zero mean and
unit std (the flow model's noise is N(0, 1)). The reconstruction PSNR (dB, 8-bit frames, peak
255) on held-out episodes is measured for the trained and the seeded VAE.

Folder (``VAE_DIR``): ``vae.safetensors`` (weights) and ``vae.json`` (architecture, data,
held-out episodes, PSNR, weights sha256); ``--vae VAE_DIR`` on ``encode`` / ``train`` uses it.
"""

from __future__ import annotations

import json
import uuid
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file

from skelpipe.dataset.files import atomic_write_text
from skelpipe.dataset.reader import DatasetReader
from skelpipe.errors import BadConfig, BadInput
from skelpipe.hashing import file_sha256

from ..presets import load_preset
from ..weights.vae import INFO, VAE_FORMAT, WEIGHTS, TinyVideoVAE, frames_to_tensor, resize_frame, tensor_to_frames
from .config import VAETrainConfig

WINDOW = 5                      # frames per training window (1 + one 4-frame latent group)


@dataclass(frozen=True)
class VAETrainResult:
    """psnr_db: {"trained", "seeded"} mean held-out PSNR in dB (and per feature under "by_feature")."""

    out: Path
    psnr_db: dict
    final_loss: float
    heldout: list[dict]


# ---- pure helpers -----------------------------------------------------------------------------

def psnr_db(sq_error_sum: float, count: int, peak: float = 255.0) -> float:
    """PSNR in dB from a sum of squared 8-bit errors over ``count`` values."""
    mse = sq_error_sum / max(count, 1)
    return float("inf") if mse == 0 else float(10.0 * np.log10(peak ** 2 / mse))


def iter_windows(frames: Iterator[np.ndarray], stride: int, every: int) -> Iterator[np.ndarray]:
    """Stream (H, W, 3) frames -> (5, H, W, 3) windows ``a, a + s, .., a + 4 s`` for a = 0, every, ..
    (only windows inside the episode); holds 4 s + 1 frames."""
    span = stride * (WINDOW - 1) + 1
    buffer: deque[np.ndarray] = deque(maxlen=span)
    for i, frame in enumerate(frames):
        buffer.append(frame)
        start = i - span + 1
        if start >= 0 and start % every == 0:
            yield np.stack([buffer[j * stride] for j in range(WINDOW)])


def latent_penalty(z: torch.Tensor) -> torch.Tensor:
    """(B, C, T', h, w) latents -> mean over channels of mean^2 + (std - 1)^2."""
    flat = z.transpose(0, 1).flatten(1)
    return (flat.mean(1) ** 2 + (flat.std(1) - 1.0) ** 2).mean()


# ---- data -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Stream:
    dataset: Path
    episode: int
    feature: str


def split_streams(cfg: VAETrainConfig) -> tuple[list[_Stream], list[_Stream]]:
    """(training streams, held-out streams): one per (dataset, episode, video feature)."""
    train, held = [], []
    for root, is_heldout in [(d, False) for d in cfg.datasets] + [(d, True) for d in cfg.heldout]:
        reader = DatasetReader(root)
        feats = [f for f in cfg.features if f in reader.video_keys]
        if not feats:
            raise BadInput(root, f"has none of the videos {', '.join(cfg.features)} (render-overlay first?)")
        n = reader.num_episodes
        for ep in range(n):
            hold = is_heldout or (not cfg.heldout and n >= 2 and ep == n - 1)
            (held if hold else train).extend(_Stream(Path(root), ep, f) for f in feats)
    if not train:
        raise BadInput(cfg.datasets[0], "no training episodes are left after holding out")
    if not held:
        raise BadInput(cfg.datasets[0], "no held-out episodes: give --heldout DATASET or datasets with >= 2 episodes")
    return train, held


def _stream_windows(s: _Stream, size: tuple[int, int], stride: int, every: int) -> Iterator[np.ndarray]:
    reader = DatasetReader(s.dataset)
    frames = (resize_frame(f, size) for f in reader.iter_video(s.episode, s.feature))
    yield from iter_windows(frames, stride, every)


def shuffled_batches(streams: list[_Stream], size, stride: int, cfg: VAETrainConfig) -> Iterator[np.ndarray]:
    """Endless seeded (B, 5, H, W, 3) uint8 batches: passes over the streams in a new order each;
    windows are collected into a buffer of ``cfg.shuffle_buffer``, which is shuffled and emptied
    in batches whenever it is full (each window is used once per pass)."""
    rng = np.random.default_rng(cfg.seed)
    b = cfg.batch_size
    buffer: list[np.ndarray] = []
    while True:
        seen = 0
        for k in rng.permutation(len(streams)):
            for window in _stream_windows(streams[k], size, stride, cfg.window_stride):
                seen += 1
                buffer.append(window)
                if len(buffer) == cfg.shuffle_buffer:
                    order = rng.permutation(len(buffer))
                    full = len(order) // b * b
                    for i in range(0, full, b):
                        yield np.stack([buffer[j] for j in order[i:i + b]])
                    buffer = [buffer[j] for j in order[full:]]
        if not seen:
            raise BadInput(streams[0].dataset, f"episodes are shorter than one window ({4 * stride + 1} frames)")


@torch.no_grad()
def heldout_psnr(vae: TinyVideoVAE, streams: list[_Stream], size, stride: int, max_windows: int) -> dict:
    """Reconstruction PSNR (dB) of non-overlapping held-out windows: {"all": dB, feature: dB}."""
    sums: dict[str, list[float]] = {}
    for s in streams:
        windows = _stream_windows(s, size, stride, stride * (WINDOW - 1) + 1)
        for _, window in zip(range(max_windows), windows):
            recon = tensor_to_frames(vae.decode(vae.encode(frames_to_tensor(window))))
            err = float(((recon.astype(np.float64) - window) ** 2).sum())
            for key in ("all", s.feature):
                acc = sums.setdefault(key, [0.0, 0])
                acc[0] += err
                acc[1] += window.size
    return {k: psnr_db(e, n) for k, (e, n) in sums.items()}


# ---- train / load -----------------------------------------------------------------------------

def train_vae(cfg: VAETrainConfig, progress: Callable[[int, float], None] | None = None) -> VAETrainResult:
    """Train, measure held-out PSNR, write VAE_DIR; ``progress(step, loss)`` after every step."""
    torch.set_num_threads(cfg.threads)
    try:
        mcfg = load_preset(cfg.preset)
    except KeyError as exc:
        raise BadConfig(None, f"preset: {exc.args[0]}") from None
    channels, size, stride = mcfg.video.latent_channels, mcfg.clip.image_size, mcfg.clip.stride
    train_streams, held_streams = split_streams(cfg)
    seeded = TinyVideoVAE.seeded(channels)
    vae = TinyVideoVAE.seeded(channels).train()          # trained from the seeded weights
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        optimizer = torch.optim.AdamW(vae.parameters(), lr=cfg.lr, weight_decay=0.0)
        scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, cfg.steps)
        loss_value = float("nan")
        for step, batch in zip(range(cfg.steps), shuffled_batches(train_streams, size, stride, cfg)):
            x = torch.cat([frames_to_tensor(w) for w in batch])                  # (B, 3, 5, H, W)
            z = vae.encode(x)
            loss = torch.nn.functional.mse_loss(vae.decode(z), x) + cfg.latent_weight * latent_penalty(z)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            scheduler.step()
            loss_value = float(loss.detach())
            if progress is not None:
                progress(step + 1, loss_value)
    vae = vae.eval().requires_grad_(False)
    trained = heldout_psnr(vae, held_streams, size, stride, cfg.heldout_windows)
    if not trained:
        raise BadInput(held_streams[0].dataset,
                       f"held-out episodes are shorter than one window ({4 * stride + 1} frames)")
    before = heldout_psnr(seeded, held_streams, size, stride, cfg.heldout_windows)
    psnr = {"trained": trained["all"], "seeded": before["all"],
            "by_feature": {f: {"trained": trained[f], "seeded": before[f]} for f in trained if f != "all"}}
    heldout = [{"dataset": str(s.dataset.resolve()), "episode": s.episode, "feature": s.feature} for s in held_streams]
    write_vae_dir(cfg, vae, psnr, loss_value, heldout, (channels, size, stride))
    return VAETrainResult(Path(cfg.out), psnr, loss_value, heldout)


def write_vae_dir(cfg: VAETrainConfig, vae: TinyVideoVAE, psnr: dict, loss: float, heldout: list[dict],
                  geometry: tuple[int, tuple[int, int], int]) -> None:
    """Weights (temporary name, then renamed) and ``vae.json`` last: a folder with a vae.json is complete."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".{WEIGHTS}.{uuid.uuid4().hex[:8]}.tmp"
    save_file({k: v.contiguous() for k, v in vae.state_dict().items()}, str(tmp), metadata={"format": VAE_FORMAT})
    tmp.replace(out / WEIGHTS)
    channels, size, stride = geometry
    info = {"format": VAE_FORMAT, "version": 1, "latent_channels": channels, "width": vae.encoder[0].out_channels,
            "preset": cfg.preset, "image_size": list(size), "window": {"frames": WINDOW, "stride": stride},
            "datasets": [str(d.resolve()) for d in cfg.datasets], "features": list(cfg.features),
            "heldout": heldout, "steps": cfg.steps, "batch_size": cfg.batch_size, "lr": cfg.lr, "seed": cfg.seed,
            "final_loss": loss, "psnr_db": psnr, "weights_sha256": file_sha256(out / WEIGHTS)}
    atomic_write_text(out / INFO, json.dumps(info, indent=2) + "\n")
