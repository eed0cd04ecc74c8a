"""Frozen video VAEs behind one interface: the Wan2.2 VAE (diffusers, local folder) and a tiny
built-in convolutional autoencoder for CPU work and tests.

Both map RGB clips ``(B, 3, T, H, W)`` in [-1, 1] with ``T % 4 == 1`` and ``H, W % 16 == 0`` to
normalised latents ``(B, C, 1 + (T-1)/4, H/16, W/16)`` with a causal first frame: latent 0 sees
frame 0 only, latent l sees frames 4l-3..4l.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
import torch
from safetensors.torch import load_file
from torch import nn

from skelpipe.errors import BadConfig, BadInput, MissingDependency
from skelpipe.hashing import file_sha256

#: a `skelpipe train-vae` folder: VAE_DIR/vae.safetensors + VAE_DIR/vae.json (format, sha256, sizes)
VAE_FORMAT = "skelwam-tiny-vae"
WEIGHTS, INFO = "vae.safetensors", "vae.json"


class VideoVAE(Protocol):
    """Encode/decode contract shared by the VAEs."""

    latent_channels: int
    temporal_compression: int
    spatial_compression: int

    def encode(self, frames: torch.Tensor) -> torch.Tensor: ...

    def decode(self, latents: torch.Tensor) -> torch.Tensor: ...


def check_clip(frames: torch.Tensor, temporal: int = 4, spatial: int = 16) -> None:
    """Raise ValueError unless frames is (B, 3, T, H, W) with T % temporal == 1, H, W % spatial == 0."""
    if frames.ndim != 5 or frames.shape[1] != 3:
        raise ValueError(f"frames must be (B, 3, T, H, W), got {tuple(frames.shape)}")
    t, h, w = frames.shape[2:]
    if (t - 1) % temporal or h % spatial or w % spatial:
        raise ValueError(f"clip {t}x{h}x{w}: need T % {temporal} == 1 and H, W multiples of {spatial}")


def frames_to_tensor(frames: np.ndarray) -> torch.Tensor:
    """(T, H, W, 3) uint8 RGB -> (1, 3, T, H, W) float32 in [-1, 1]."""
    x = torch.from_numpy(np.ascontiguousarray(frames)).float().div(127.5).sub(1.0)
    return x.permute(3, 0, 1, 2)[None]


def tensor_to_frames(x: torch.Tensor) -> np.ndarray:
    """(1, 3, T, H, W) in [-1, 1] -> (T, H, W, 3) uint8 RGB."""
    x = ((x[0].clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8)
    return x.permute(1, 2, 3, 0).cpu().numpy()


class TinyVideoVAE(nn.Module):
    """A small deterministic conv autoencoder with the Wan VAE's geometry (4x time, 16x space).

    Each latent frame encodes a group of 4 frames stacked on channels; the clip is front-padded
    with 3 copies of frame 0, so the first latent is causal. Latents are used as they come
    (no per-channel statistics).
    """

    temporal_compression = 4
    spatial_compression = 16

    def __init__(self, latent_channels: int = 4, width: int = 32):
        super().__init__()
        self.latent_channels = latent_channels
        r = self.temporal_compression
        down, up = [], []
        for i in range(4):                                                 # 2^4 = 16x
            down += [nn.Conv2d(3 * r if i == 0 else width, width, 3, stride=2, padding=1), nn.SiLU()]
            up += [nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv2d(width, width, 3, padding=1), nn.SiLU()]
        self.encoder = nn.Sequential(*down, nn.Conv2d(width, latent_channels, 1))
        self.decoder = nn.Sequential(nn.Conv2d(latent_channels, width, 3, padding=1), nn.SiLU(), *up,
                                     nn.Conv2d(width, 3 * r, 3, padding=1), nn.Tanh())

    @staticmethod
    def seeded(latent_channels: int = 4, seed: int = 0) -> TinyVideoVAE:
        """The untrained VAE with weights drawn under ``seed`` (global RNG state untouched), in eval mode."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return TinyVideoVAE(latent_channels).eval()

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, 3, T, H, W) in [-1, 1] -> (B, C, T', H/16, W/16)."""
        check_clip(frames, self.temporal_compression, self.spatial_compression)
        r = self.temporal_compression
        b, _, t, h, w = frames.shape
        padded = torch.cat([frames[:, :, :1].expand(-1, -1, r - 1, -1, -1), frames], dim=2)  # (B, 3, 4T', H, W)
        groups = padded.unflatten(2, (-1, r)).permute(0, 2, 1, 3, 4, 5)    # (B, T', 3, 4, H, W)
        z = self.encoder(groups.reshape(-1, 3 * r, h, w))                   # (B T', C, h, w)
        return z.unflatten(0, (b, -1)).transpose(1, 2)                      # (B, C, T', h, w)

    def decode(self, latents: torch.Tensor) -> torch.Tensor:
        """(B, C, T', h, w) -> (B, 3, 1 + 4 (T' - 1), 16h, 16w) in [-1, 1]."""
        r = self.temporal_compression
        b, _, tl = latents.shape[:3]
        x = self.decoder(latents.transpose(1, 2).flatten(0, 1))             # (B T', 12, H, W)
        x = x.unflatten(1, (3, r)).unflatten(0, (b, tl))                    # (B, T', 3, 4, H, W)
        x = x.permute(0, 2, 1, 3, 4, 5).flatten(2, 3)                       # (B, 3, 4T', H, W)
        return x[:, :, r - 1:]


class WanVAE(nn.Module):
    """The frozen Wan2.2 VAE through diffusers' ``AutoencoderKLWan``, loaded from a local folder.

    Latents are normalised with the checkpoint's per-channel ``latents_mean`` / ``latents_std``.
    """

    temporal_compression = 4
    spatial_compression = 16

    def __init__(self, autoencoder: nn.Module):
        super().__init__()
        self.autoencoder = autoencoder.eval().requires_grad_(False)
        cfg = autoencoder.config
        self.latent_channels = int(cfg.z_dim)
        shape = (1, self.latent_channels, 1, 1, 1)
        self.register_buffer("mean", torch.tensor(cfg.latents_mean, dtype=torch.float32).view(shape))
        self.register_buffer("std", torch.tensor(cfg.latents_std, dtype=torch.float32).view(shape))

    @staticmethod
    def from_local(folder: str | Path, dtype: torch.dtype = torch.float32) -> WanVAE:
        """Load from ``folder`` (a VAE folder or a model root with ``vae/``); never downloads."""
        try:
            from diffusers import AutoencoderKLWan
        except ImportError:
            raise MissingDependency(folder, "the Wan VAE needs diffusers: install the 'wan' extra "
                                            "(pip install -e '.[wan]')") from None
        folder = Path(folder)
        if (folder / "vae" / "config.json").is_file():
            folder = folder / "vae"
        if not (folder / "config.json").is_file():
            raise BadInput(folder, "no Wan VAE here (config.json missing)")
        return WanVAE(AutoencoderKLWan.from_pretrained(str(folder), local_files_only=True, torch_dtype=dtype))

    @torch.no_grad()
    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        check_clip(frames)
        dtype = next(self.autoencoder.parameters()).dtype
        z = self.autoencoder.encode(frames.to(dtype)).latent_dist.mode().float()
        return (z - self.mean) / self.std

    @torch.no_grad()
    def decode(self, latents: torch.Tensor) -> torch.Tensor:
        dtype = next(self.autoencoder.parameters()).dtype
        return self.autoencoder.decode((latents * self.std + self.mean).to(dtype)).sample.float()


def resize_frame(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) uint8 -> (h, w, 3) uint8 at ``size`` = (h, w) (area filter; no-op if equal)."""
    if rgb.shape[:2] == tuple(size):
        return rgb
    return cv2.resize(rgb, (size[1], size[0]), interpolation=cv2.INTER_AREA)


def is_vae_dir(path: str | Path) -> bool:
    p = Path(path) / INFO
    return p.is_file() and json.loads(p.read_text()).get("format") == VAE_FORMAT


def load_trained_vae(folder: str | Path, latent_channels: int) -> TinyVideoVAE:
    """The frozen tiny VAE of a ``train-vae`` folder (weights checked against vae.json)."""
    folder = Path(folder)
    info = json.loads((folder / INFO).read_text())
    if info["latent_channels"] != latent_channels:
        raise BadConfig(folder, f"vae: {info['latent_channels']} latent channels, the preset needs {latent_channels}")
    weights = folder / WEIGHTS
    if not weights.is_file() or file_sha256(weights) != info["weights_sha256"]:
        raise BadInput(weights, "missing or not the weights vae.json describes (sha256 differs)")
    vae = TinyVideoVAE(latent_channels, info["width"])
    vae.load_state_dict(load_file(str(weights)))
    return vae.eval().requires_grad_(False)
