"""Keypoint-Expert initialisation by interpolation (skelwam_model/weights/init_interp.py)."""

import math
from dataclasses import replace

import pytest
import torch

from skelwam_model.modeling.mot import MoT
from skelwam_model.presets import load_preset
from skelwam_model.weights.init_interp import init_keypoint_expert, interpolate_state_dict, resample_tensor


def test_resample_shapes_and_alpha_rules():
    cases = {  # (src, dst) -> alpha, paper widths scaled down by 64 (3072 -> 48, 1024 -> 16)
        ((48, 48), (48, 16)): math.sqrt(3),            # q/k/v.weight
        ((48, 48), (16, 48)): 1.0,                     # o.weight
        ((224, 48), (64, 16)): math.sqrt(3),           # ffn.0
        ((48, 224), (16, 64)): math.sqrt(3.5),         # ffn.2
        ((1, 6, 48), (1, 6, 16)): math.sqrt(3),        # modulation (the ndim quirk)
        ((48,), (16,)): 1.0,                           # biases and norms
    }
    for (src, dst), alpha in cases.items():
        out, used = resample_tensor(torch.randn(src), dst)
        assert tuple(out.shape) == dst and used == pytest.approx(alpha)


def test_linear_profiles_survive_resampling_exactly():
    ramp = torch.linspace(-1, 1, 48, dtype=torch.float64)
    out, _ = resample_tensor(ramp, (16,))
    torch.testing.assert_close(out, torch.linspace(-1, 1, 16, dtype=torch.float64))
    plane = ramp[:, None] + 2 * ramp[None, :]                 # (48, 48) bilinear
    out, alpha = resample_tensor(plane, (16, 32))
    lin16, lin32 = torch.linspace(-1, 1, 16, dtype=torch.float64), torch.linspace(-1, 1, 32, dtype=torch.float64)
    torch.testing.assert_close(out / alpha, lin16[:, None] + 2 * lin32[None, :])


def test_variance_preserving_scale_on_a_matmul():
    g = torch.Generator().manual_seed(0)
    weight = torch.randn(256, 768, generator=g) / math.sqrt(768)   # var(W x) = 1 for unit x
    small, _ = resample_tensor(weight, (256, 256))
    x = torch.randn(256, 4000, generator=g)
    # without alpha the output variance falls to ~1/3 (0.22 here: resampling also averages
    # neighbouring weights); with alpha = sqrt(3) it stays near the source's 1 (0.67 here)
    assert 0.5 < float((small @ x).var()) < 1.2
    assert float((small / math.sqrt(3) @ x).var()) < 0.3


def test_identity_at_equal_width_and_report():
    cfg = load_preset("tiny")      # keypoint 96 wide (>= 84 + 2); the video stream widened to match
    same = cfg.with_(video=replace(cfg.video, dim=cfg.keypoint.dim, ffn_dim=cfg.keypoint.ffn_dim, num_heads=3))
    mot = MoT(same)
    src = mot.video.state_dict()
    sd, report = interpolate_state_dict(src, mot.keypoint)
    assert not report.resampled
    for key in report.copied:
        assert torch.equal(sd[key], src[key])
    assert "blocks.0.self_attn.q.weight" in report.copied and "head.modulation" in report.copied
    assert set(report.new) == {"keypoint_encoder.weight", "keypoint_encoder.bias", "hand_embedding",
                               "role_embedding", "head.head.weight", "head.head.bias"}
    assert "blocks.0.cross_attn.q.weight" in report.unused_source
    assert "text_embedding.0.weight" in report.unused_source


def test_in_place_init_resamples_and_keeps_the_keypoint_head_zero():
    mot = MoT(load_preset("tiny"))                          # video 64 wide, keypoint 96 wide
    before = {k: v.clone() for k, v in mot.video.state_dict().items()}
    report = init_keypoint_expert(mot)
    assert all(torch.equal(v, before[k]) for k, v in mot.video.state_dict().items())   # source untouched
    q = report.resampled["blocks.0.self_attn.q.weight"]
    assert q == {"src": [64, 64], "dst": [64, 96], "alpha": pytest.approx(math.sqrt(64 / 96))}
    assert report.resampled["blocks.1.ffn.2.weight"]["dst"] == [96, 384]
    assert "blocks.0.self_attn.norm_q.weight" in report.copied   # 2 x 32 across heads, unchanged
    assert torch.equal(mot.keypoint.head.head.weight, torch.zeros_like(mot.keypoint.head.head.weight))
    assert "copied" in report.summary()
