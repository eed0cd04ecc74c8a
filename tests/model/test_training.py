"""The training API: losses per mode and overfitting one batch (skelwam_model/modeling/model.py)."""

import pytest
import torch

from skelwam_model import SkelWAM, TrainMode

from .conftest import make_batch


def test_overfits_one_batch_within_50_steps(cfg):
    torch.manual_seed(0)
    model = SkelWAM(cfg)
    batch = make_batch(cfg, batch=2)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=3e-3,
                            betas=(0.9, 0.95), weight_decay=0.0)
    history = []
    for _ in range(50):
        # the same noise and flow times every step: one fixed regression problem
        losses = model.losses(batch, TrainMode.JOINT, torch.Generator().manual_seed(0))
        opt.zero_grad()
        losses.total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        history.append(losses.as_floats())
    first, last = history[0], history[-1]
    for term in ("total", "video", "keypoint", "action"):
        assert last[term] < 0.5 * first[term], (term, first[term], last[term])


def test_modes_select_the_losses(cfg):
    model = SkelWAM(cfg)
    batch = make_batch(cfg)
    g = lambda: torch.Generator().manual_seed(0)
    joint = model.losses(batch, TrainMode.JOINT, g())
    mot_only = model.losses(batch, TrainMode.MOT, g())
    assert mot_only.action == 0 and mot_only.video > 0 and mot_only.keypoint > 0
    terms = joint.as_floats()
    assert terms["total"] == pytest.approx(terms["video"] + 2 * terms["keypoint"] + 2 * terms["action"],
                                               rel=1e-6)
    action_only = model.losses(batch, TrainMode.ACTION, g())
    assert action_only.video == 0 and action_only.keypoint == 0 and action_only.action > 0
    action_only.total.backward()
    assert all(p.grad is None for p in model.mot.parameters())
    human = dict(batch, action_valid=torch.zeros(2, 73, dtype=torch.bool))
    assert model.losses(human, TrainMode.JOINT, g()).action == 0


def test_bad_batch_shapes_name_the_key(cfg):
    model = SkelWAM(cfg)
    batch = make_batch(cfg)
    batch["keypoints"] = batch["keypoints"][:, :12]
    with pytest.raises(ValueError, match="keypoints"):
        model.losses(batch)


def test_bfloat16_training_step_runs_with_fp32_norm_islands(cfg):
    torch.manual_seed(0)
    model = SkelWAM(cfg).to(torch.bfloat16)
    batch = {k: v.to(torch.bfloat16) for k, v in make_batch(cfg).items()}
    losses = model.losses(batch, TrainMode.JOINT, torch.Generator().manual_seed(0))
    losses.total.backward()
    assert torch.isfinite(losses.total) and losses.video > 0
    grad = model.mot.keypoint.blocks[0].ffn[0].weight.grad
    assert grad is not None and grad.dtype == torch.bfloat16 and torch.isfinite(grad).all()


def test_stage_two_freezes_the_mot_and_trains_only_the_action_expert(cfg):
    model = SkelWAM(cfg)
    with torch.no_grad():
        model.mot.video.patch_embedding.weight.mul_(2.0)     # "stage 1 changed P_v"
    model.start_action_stage()
    assert torch.equal(model.action_expert.video_patch_embedding.weight, model.mot.video.patch_embedding.weight)
    params = model.trainable_parameters(TrainMode.ACTION)
    assert params and not any(p.requires_grad for p in model.mot.parameters())
    assert all(p.requires_grad for p in params)
    assert not any(p is model.action_expert.video_patch_embedding.weight for p in params)
    joint = SkelWAM(cfg).trainable_parameters(TrainMode.JOINT)
    assert len(joint) > len(params)
