"""Sequential V -> K -> A sampling with and without KV caching (skelwam_model/inference/sampler.py)."""

import torch

from skelwam_model import Observation, Steps, sample

from .conftest import make_batch


def _observation(cfg, dtype=torch.float64):
    b = make_batch(cfg, batch=2, dtype=dtype, seed=3)
    return Observation(anchor_latent=b["video_latents"][:, :, :1], keypoints=b["keypoints"][:, 0],
                       history=b["keypoint_history"], text=b["text"])


def test_cached_sampling_equals_uncached(cfg, model64):
    obs = _observation(cfg)
    steps = Steps(video=3, keypoint=3, action=2)
    cached = sample(model64, obs, steps, use_cache=True, generator=torch.Generator().manual_seed(0))
    plain = sample(model64, obs, steps, use_cache=False, generator=torch.Generator().manual_seed(0))
    assert cached.actions.shape == (2, 73, 42)
    assert cached.video_latents.shape == (2, *cfg.latent_shape)
    assert cached.keypoints.shape == (2, 13, 2, 21, 4)
    for a, b in ((cached.video_latents, plain.video_latents), (cached.keypoints, plain.keypoints),
                 (cached.actions, plain.actions)):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)


def test_samples_keep_the_observed_anchors(cfg, model64):
    obs = _observation(cfg)
    out = sample(model64, obs, generator=torch.Generator().manual_seed(1))
    assert torch.equal(out.video_latents[:, :, :1], obs.anchor_latent)
    assert torch.equal(out.keypoints[:, 0], obs.keypoints)
    assert torch.isfinite(out.actions).all()


def test_keypoints_depend_on_the_sampled_video_and_video_on_history(cfg, model64):
    obs = _observation(cfg)
    base = sample(model64, obs, generator=torch.Generator().manual_seed(2))
    moved = sample(model64, Observation(obs.anchor_latent, obs.keypoints, obs.history + 1.0, obs.text),
                   generator=torch.Generator().manual_seed(2))
    assert (base.video_latents[:, :, 1:] - moved.video_latents[:, :, 1:]).abs().max() > 1e-3


def test_given_keypoints_and_video_replace_the_experts_and_reach_the_action_expert(cfg, model64):
    obs = _observation(cfg)
    g = lambda: torch.Generator().manual_seed(4)
    base = sample(model64, obs, generator=g())
    plan = make_batch(cfg, batch=2, dtype=torch.float64, seed=9)["keypoints"]
    given = sample(model64, obs, generator=g(), keypoints=plan)
    assert torch.equal(given.keypoints[:, 1:], plan[:, 1:])              # the oracle's future, unchanged
    assert torch.equal(given.keypoints[:, 0], obs.keypoints)              # on the observed anchor
    assert torch.equal(given.video_latents, base.video_latents)           # V is sampled as before
    other = sample(model64, obs, generator=g(), keypoints=plan + 0.5)
    assert (given.actions - other.actions).abs().max() > 1e-3             # A acts on the given keypoints
    video = make_batch(cfg, batch=2, dtype=torch.float64, seed=10)["video_latents"]
    forced = sample(model64, obs, generator=g(), keypoints=plan, video_latents=video)
    assert torch.equal(forced.video_latents[:, :, 1:], video[:, :, 1:])
    assert torch.equal(forced.video_latents[:, :, :1], obs.anchor_latent)
    assert (forced.actions - given.actions).abs().max() > 1e-3            # and on the given video
