"""Frozen-part interfaces: the built-in video VAE and the text encoders (vae.py, text.py)."""

import importlib.util

import numpy as np
import pytest
import torch

from skelpipe.errors import BadInput, MissingDependency
from skelwam_model.weights.text import HashTextEncoder, PrecomputedT5, write_precomputed
from skelwam_model.weights.vae import TinyVideoVAE, WanVAE, frames_to_tensor, tensor_to_frames


def test_tiny_vae_geometry_and_causal_first_frame():
    torch.manual_seed(0)
    vae = TinyVideoVAE(latent_channels=4)
    clip = torch.rand(1, 3, 13, 64, 64) * 2 - 1
    with torch.no_grad():
        z = vae.encode(clip)
        assert z.shape == (1, 4, 4, 4, 4)                  # T' = 1 + 12/4, 64/16
        assert vae.decode(z).shape == clip.shape
        moved = clip.clone()
        moved[:, :, 5] += 0.5                              # frames 5..8 form latent 2
        changed = (vae.encode(moved) - z).abs().amax(dim=(0, 1, 3, 4))
    assert changed[2] > 0 and changed[[0, 1, 3]].max() == 0
    with pytest.raises(ValueError, match="T % 4 == 1"):
        vae.encode(torch.zeros(1, 3, 12, 64, 64))


def test_tiny_vae_learns_to_reconstruct():
    torch.manual_seed(0)
    vae = TinyVideoVAE(latent_channels=8, width=8)
    yy, xx = np.mgrid[0:16, 0:16] / 15.0                    # smooth frames a 16x VAE can represent
    frames = np.stack([np.stack([xx, yy, (xx + yy + t / 5) % 1.0], -1) for t in range(5)])
    clip = frames_to_tensor((frames * 255).astype(np.uint8))
    opt = torch.optim.Adam(vae.parameters(), lr=1e-2)
    losses = []
    for _ in range(15):
        loss = (vae.decode(vae.encode(clip)) - clip).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.6 * losses[0]
    back = tensor_to_frames(clip)
    assert back.shape == (5, 16, 16, 3) and back.dtype == np.uint8
    assert np.abs(back.astype(int) - (frames * 255).astype(np.uint8)).max() <= 1


@pytest.mark.skipif(importlib.util.find_spec("diffusers") is not None, reason="diffusers is installed")
def test_wan_vae_names_the_extra_when_diffusers_is_missing(tmp_path):
    with pytest.raises(MissingDependency, match="wan"):
        WanVAE.from_local(tmp_path)


def test_precomputed_t5_round_trip_with_zero_padding(tmp_path):
    path = tmp_path / "t5.safetensors"
    prompts = ["stack cups", "pour water"]
    rows = [torch.randn(3, 16), torch.randn(12, 16)]
    write_precomputed(path, prompts, rows)
    enc = PrecomputedT5(path, text_len=8)
    out = enc.encode(["pour water", "stack cups"])
    assert out.shape == (2, 8, 16) and enc.text_dim == 16
    torch.testing.assert_close(out[0], rows[1][:8])        # truncated to text_len
    torch.testing.assert_close(out[1, :3], rows[0])
    assert (out[1, 3:] == 0).all()                          # zero padding
    with pytest.raises(BadInput, match="no embedding for prompt"):
        enc.encode(["open drawer"])
    with pytest.raises(BadInput):
        PrecomputedT5(tmp_path / "absent.safetensors")


def test_hash_text_encoder_is_deterministic():
    enc = HashTextEncoder(text_dim=32, text_len=8)
    a, b = enc.encode(["Stack cups", "pour water"]), HashTextEncoder(32, 8).encode(["stack cups", "pour water"])
    assert a.shape == (2, 8, 32)
    torch.testing.assert_close(a, b)
    assert not torch.allclose(a[0, :2], a[1, :2]) and (a[:, 2:] == 0).all()


def test_wan_vae_loads_a_local_autoencoder_and_keeps_the_wan22_geometry(tmp_path):
    """A tiny randomly initialised AutoencoderKLWan with the Wan2.2 layout (2x2 patchify, residual,
    4x time, 16x space) saved with save_pretrained, loaded offline by WanVAE.from_local."""
    diffusers = pytest.importorskip("diffusers")
    z = 4
    torch.manual_seed(0)
    ae = diffusers.AutoencoderKLWan(base_dim=8, decoder_base_dim=8, z_dim=z, dim_mult=[1, 2, 2, 2],
                                    num_res_blocks=1, temperal_downsample=[False, True, True],
                                    is_residual=True, in_channels=12, out_channels=12, patch_size=2,
                                    latents_mean=[0.1] * z, latents_std=[2.0] * z,
                                    scale_factor_spatial=16)
    ae.save_pretrained(tmp_path / "model" / "vae")
    vae = WanVAE.from_local(tmp_path / "model")                  # a model root with vae/ inside
    assert vae.latent_channels == z and not any(p.requires_grad for p in vae.parameters())
    frames = torch.rand(1, 3, 5, 64, 64) * 2 - 1                  # (B, 3, T, H, W) in [-1, 1]
    latents = vae.encode(frames)
    assert latents.shape == (1, z, 2, 4, 4)                      # T' = 1 + (5 - 1) / 4, 64 / 16
    raw = ae.encode(frames).latent_dist.mode()
    assert torch.allclose(latents, (raw - 0.1) / 2.0, atol=1e-6)  # normalised by latents_mean/std
    assert vae.decode(latents).shape == frames.shape
