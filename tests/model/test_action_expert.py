"""The causal Action Expert: isolation from the MoT, frozen P_v, causality (action_expert.py)."""

from dataclasses import replace

import torch

from skelwam_model import SkelWAM, TrainMode

from .conftest import make_batch, randomise


def test_action_loss_reaches_no_mot_parameter_and_pv_is_frozen(cfg):
    model = SkelWAM(cfg)
    expert = model.action_expert
    assert not expert.video_patch_embedding.weight.requires_grad
    assert torch.equal(expert.video_patch_embedding.weight, model.mot.video.patch_embedding.weight)
    assert expert.video_patch_embedding.weight.data_ptr() != model.mot.video.patch_embedding.weight.data_ptr()
    batch = make_batch(cfg)
    batch["video_latents"].requires_grad_(True)
    losses = model.losses(batch, TrainMode.JOINT, torch.Generator().manual_seed(0))
    losses.action.backward()
    assert all(p.grad is None for p in model.mot.parameters())
    assert batch["video_latents"].grad is None
    assert expert.action_encoder.weight.grad is not None and expert.video_proj.weight.grad is not None
    assert expert.video_patch_embedding.weight.grad is None

    frozen = expert.video_patch_embedding.weight.clone()
    opt = torch.optim.AdamW(expert.trainable_parameters(), lr=1e-2)
    opt.step()
    assert torch.equal(expert.video_patch_embedding.weight, frozen)


def test_copy_video_projection_refreshes_the_frozen_copy(cfg):
    model = SkelWAM(cfg)
    with torch.no_grad():
        model.mot.video.patch_embedding.weight.add_(1.0)
    assert not torch.equal(model.action_expert.video_patch_embedding.weight, model.mot.video.patch_embedding.weight)
    model.action_expert.copy_video_projection(model.mot.video.patch_embedding)
    assert torch.equal(model.action_expert.video_patch_embedding.weight, model.mot.video.patch_embedding.weight)
    assert not model.action_expert.video_patch_embedding.weight.requires_grad


def test_action_steps_see_only_past_conditions(cfg):
    torch.manual_seed(0)
    expert = SkelWAM(cfg).double().action_expert.eval()
    randomise(expert)
    b = make_batch(cfg, batch=1, dtype=torch.float64)
    actions, video = b["actions"], b["video_latents"]
    keypoints = torch.cat([b["keypoint_history"], b["keypoints"]], dim=1)      # (1, 16, 2, 21, 4)
    t = torch.tensor([500.0], dtype=torch.float64)
    with torch.no_grad():
        base = expert(actions, t, video, keypoints)
        v2 = video.clone()
        v2[:, :, 2] += 1.0                                 # latent 2 is stamped at control step 48
        out_v = expert(actions, t, v2, keypoints)
        k2 = keypoints.clone()
        k2[:, 3 + 4] += 1.0                                # keypoint frame 4 appears at step 24
        out_k = expert(actions, t, video, k2)
        a2 = actions.clone()
        a2[:, 30] += 1.0
        out_a = expert(a2, t, video, keypoints)
    for out, first in ((out_v, 48), (out_k, 24), (out_a, 30)):
        torch.testing.assert_close(out[:, :first], base[:, :first], rtol=1e-10, atol=1e-10)
        assert (out[:, first] - base[:, first]).abs().max() > 1e-4


def test_keypoint_lookahead_shows_a_frame_n_strides_early(cfg):
    """With look-ahead n = 2 (tiny128's), keypoint frame 4 first reaches step s * (4 - 2) = 12."""
    cfg = cfg.with_(action=replace(cfg.action, keypoint_lookahead=2))
    torch.manual_seed(0)
    expert = SkelWAM(cfg).double().action_expert.eval()
    randomise(expert)
    b = make_batch(cfg, batch=1, dtype=torch.float64)
    keypoints = torch.cat([b["keypoint_history"], b["keypoints"]], dim=1)
    k2 = keypoints.clone()
    k2[:, cfg.clip.history + 4] += 1.0
    t = torch.tensor([500.0], dtype=torch.float64)
    with torch.no_grad():
        base = expert(b["actions"], t, b["video_latents"], keypoints)
        out = expert(b["actions"], t, b["video_latents"], k2)
    torch.testing.assert_close(out[:, :12], base[:, :12], rtol=1e-10, atol=1e-10)
    assert (out[:, 12] - base[:, 12]).abs().max() > 1e-4
