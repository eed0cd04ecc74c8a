"""Shared helpers for the model tests: the tiny preset, a random batch, randomised weights."""

from __future__ import annotations

import pytest
import torch

from skelwam_model import SkelWAM, SkelWAMConfig
from skelwam_model.presets import load_preset

torch.set_num_threads(1)  # the CI box is shared; 2 threads under contention are slower


def make_batch(cfg: SkelWAMConfig, batch: int = 2, dtype=torch.float32, seed: int = 0) -> dict:
    """A random batch in the layout ``SkelWAM.losses`` expects (keypoint m channel = +-0.5)."""
    g = torch.Generator().manual_seed(seed)
    rand = lambda *shape: torch.randn(*shape, generator=g, dtype=dtype)

    def keypoints(frames):
        kp = rand(batch, frames, *cfg.keypoint_shape)
        valid = torch.rand(batch, frames, 2, 21, 1, generator=g) > 0.2
        return torch.cat([kp[..., :3] * valid, valid.to(dtype) - 0.5], dim=-1)

    return {
        "video_latents": rand(batch, *cfg.latent_shape),
        "keypoints": keypoints(cfg.clip.num_frames),
        "keypoint_history": keypoints(cfg.clip.history),
        "text": rand(batch, cfg.video.text_len, cfg.video.text_dim),
        "actions": rand(batch, cfg.clip.action_len, cfg.action.action_dim),
    }


@torch.no_grad()
def randomise(module: torch.nn.Module, std: float = 0.3, seed: int = 0) -> None:
    """Overwrite every trainable parameter with noise, so zero-initialised heads and gates do
    not make outputs trivially independent of their inputs."""
    g = torch.Generator().manual_seed(seed)
    for p in module.parameters():
        if p.requires_grad:
            p.copy_(torch.randn(p.shape, generator=g, dtype=p.dtype) * std)


@pytest.fixture
def cfg() -> SkelWAMConfig:
    return load_preset("tiny")


@pytest.fixture
def model64(cfg) -> SkelWAM:
    """The tiny model in float64 with random weights (for exact-equivalence checks)."""
    torch.manual_seed(0)
    model = SkelWAM(cfg).double().eval()
    randomise(model)
    return model
