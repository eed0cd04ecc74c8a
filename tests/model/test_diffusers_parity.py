"""Optional: the Video Expert equals a tiny diffusers ``WanTransformer3DModel`` (skips without diffusers).

The diffusers weights go through a real safetensors file and ``load_wan_checkpoint``'s key
converter. One latent frame makes the stream's block-causal mask full, as in plain Wan.
"""

import pytest
import torch
from safetensors.torch import save_file

from skelwam_model import ClipConfig
from skelwam_model.modeling.masks import Stream
from skelwam_model.modeling.mot import MoT
from skelwam_model.presets import load_preset
from skelwam_model.weights.wan_io import load_wan_checkpoint

diffusers = pytest.importorskip("diffusers")


def test_video_expert_matches_diffusers_wan(tmp_path):
    cfg = load_preset("tiny").with_(clip=ClipConfig(num_frames=1, image_size=(128, 128)))
    v = cfg.video
    torch.manual_seed(0)
    reference = diffusers.WanTransformer3DModel(
        patch_size=v.patch, num_attention_heads=v.num_heads, attention_head_dim=v.head_dim,
        in_channels=v.latent_channels, out_channels=v.latent_channels, text_dim=v.text_dim,
        freq_dim=v.freq_dim, ffn_dim=v.ffn_dim, num_layers=v.num_layers, cross_attn_norm=True,
        qk_norm="rms_norm_across_heads", eps=v.eps).eval()
    with torch.no_grad():
        for p in reference.parameters():
            p.copy_(torch.randn_like(p) * 0.2)
    save_file({k: t.contiguous() for k, t in reference.state_dict().items()},
              str(tmp_path / "diffusion_pytorch_model.safetensors"))
    mot = MoT(cfg).eval()
    report = load_wan_checkpoint(mot.video, tmp_path)
    assert report.naming == "diffusers" and not report.unexpected and report.missing == report.new

    latents = torch.randn(2, *cfg.latent_shape)                    # (2, 4, 1, 8, 8)
    text = torch.randn(2, v.text_len, v.text_dim)
    t = torch.tensor([[250.0], [800.0]])                           # per latent frame
    with torch.no_grad():
        tokens = mot.video_tokens(latents, t, Stream.VIDEO_NOISY)
        hidden = mot.run(tokens, None, mot.video.embed_text(text))[0]
        ours = mot.video_velocity(hidden, tokens)
        per_token = t.repeat_interleave(cfg.video_tokens, dim=1)   # (2, 16) TI2V per-token timesteps
        theirs = reference(latents, timestep=per_token, encoder_hidden_states=text).sample
    torch.testing.assert_close(ours, theirs, rtol=1e-4, atol=1e-4)
