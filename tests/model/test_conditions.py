"""The paper's ablations as model settings (Condition): streams, masks, parameters, losses, sampling."""

import pytest
import torch

from skelwam_model import SkelWAM, SkelWAMConfig, TrainMode
from skelwam_model.inference.sampler import Observation, sample
from skelwam_model.modeling.config import Condition
from skelwam_model.modeling.masks import Stream, joint_meta, mot_streams, stream_mask, stream_meta
from skelwam_model.presets import load_preset

from .conftest import make_batch

WITH_KP = (Condition.SKELETON, Condition.KEYPOINTS)
WITHOUT_KP = (Condition.OVERLAY, Condition.RGB)


def _cfg(condition: Condition) -> SkelWAMConfig:
    return load_preset("tiny").with_(condition=condition)


def test_condition_picks_the_video_and_the_streams():
    assert [c.video_feature for c in Condition] == ["observation.images.overlay", "observation.images.rgb",
                                                    "observation.images.overlay", "observation.images.rgb"]
    for c in WITH_KP:
        assert mot_streams(_cfg(c)) == tuple(Stream) and _cfg(c).seq_len == 64
    for c in WITHOUT_KP:
        assert mot_streams(_cfg(c)) == (Stream.VIDEO_NOISY,) and _cfg(c).seq_len == _cfg(c).video_tokens == 16


@pytest.mark.parametrize("condition", list(Condition))
def test_attention_mask_is_the_papers_for_each_variant(condition):
    cfg = _cfg(condition)
    meta = joint_meta(cfg)
    mask = stream_mask(meta, meta)
    frame = torch.arange(cfg.video_tokens) // cfg.tokens_per_latent_frame
    video_causal = frame[None, :] <= frame[:, None]
    if not condition.has_keypoints:
        # "w/o keypoints" / "w/o both": v^n alone, block-causal in time
        assert mask.shape == (16, 16) and torch.equal(mask, video_causal)
        return
    sizes = {s: len(stream_meta(cfg, s)) for s in Stream}
    start = {s: sum(sizes[t] for t in Stream if t < s) for s in Stream}
    block = lambda q, k: mask[start[q]:start[q] + sizes[q], start[k]:start[k] + sizes[k]]
    allowed = {(Stream.VIDEO_NOISY, Stream.KP_HISTORY), (Stream.KP_NOISY, Stream.VIDEO_COND)}
    for q in Stream:
        for k in Stream:
            if q == k:
                continue
            assert block(q, k).all() if (q, k) in allowed else not block(q, k).any(), (condition, q, k)
    assert torch.equal(block(Stream.VIDEO_NOISY, Stream.VIDEO_NOISY), video_causal)


@pytest.mark.parametrize("condition", WITHOUT_KP)
def test_a_removed_stream_has_no_parameters_in_the_loss(condition):
    cfg = _cfg(condition)
    torch.manual_seed(0)
    model = SkelWAM(cfg)
    full = SkelWAM(load_preset("tiny"))
    assert model.mot.keypoint is None
    names = {n for n, _ in model.named_parameters()}
    assert not any("keypoint" in n or "hand_embedding" in n for n in names), sorted(names)
    assert {n for n, _ in full.named_parameters()} > names
    assert "mot.video.role_embedding" in names       # v^n keeps its role embedding
    batch = make_batch(cfg)
    del batch["keypoints"], batch["keypoint_history"]   # not read without keypoint streams
    terms = model.losses(batch, TrainMode.JOINT, torch.Generator().manual_seed(0))
    assert terms.keypoint == 0 and terms.video > 0 and terms.action > 0
    terms.total.backward()
    trained = [n for n, p in model.named_parameters() if p.requires_grad]
    assert all(model.get_parameter(n).grad is not None for n in trained if n.startswith("mot.video.blocks"))


@pytest.mark.parametrize("condition", list(Condition))
def test_sampling_follows_the_streams(condition):
    cfg = _cfg(condition)
    torch.manual_seed(0)
    model = SkelWAM(cfg).eval()
    b = make_batch(cfg, batch=1)
    obs = Observation(b["video_latents"][:, :, :1], b["keypoints"][:, 0] if condition.has_keypoints else None,
                      b["keypoint_history"] if condition.has_keypoints else None, b["text"])
    pred = sample(model, obs, generator=torch.Generator().manual_seed(0))
    assert pred.actions.shape == (1, 73, cfg.action.action_dim)
    assert pred.video_latents.shape == (1, *cfg.latent_shape)
    assert (pred.keypoints is not None) == condition.has_keypoints
    cached = sample(model, obs, use_cache=False, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(pred.actions, cached.actions, atol=1e-5)
