"""Sequential Euler sampling V -> K -> A with key/value caching of the clean streams.

1. prefill k^h (it only attends to itself, t = 0); 2. V: N_v Euler steps of G1 = {v^n, k^h};
3. K: v^c := sampled V (t = 0), prefill it, N_k Euler steps of G2 = {v^c, k^n};
4. A: N_a Euler steps of the Action Expert on (V, [K_h; K]). Anchors are re-imposed after
every step. With ``use_cache=False`` every step recomputes the condition streams (same result).
Without keypoint streams (conditions ``overlay`` / ``rgb``) steps 1 and 3 are skipped and A is
conditioned on V alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..modeling.flow import euler_step
from ..modeling.masks import Stream
from ..modeling.model import SkelWAM


@dataclass(frozen=True)
class Observation:
    """What the robot has now. anchor_latent: (B, C, 1, H', W') VAE latent of the current overlay
    frame; keypoints: (B, 2, 21, 4) current normalised keypoints k_0; history: (B, H, 2, 21, 4),
    oldest first, ending at k_0; text: (B, L, text_dim). keypoints and history are ignored (may be
    None) when the model has no keypoint streams."""

    anchor_latent: torch.Tensor
    keypoints: torch.Tensor | None
    history: torch.Tensor | None
    text: torch.Tensor


@dataclass(frozen=True)
class Prediction:
    """actions: (B, L_a, d_a); video_latents: (B, C, F', H', W'); keypoints: (B, T, 2, 21, 4)
    (None without keypoint streams)."""

    actions: torch.Tensor
    video_latents: torch.Tensor
    keypoints: torch.Tensor | None


@dataclass(frozen=True)
class Steps:
    """Euler steps per flow (real 3/3/5, sim 10/10/5)."""

    video: int
    keypoint: int
    action: int


def _frame_t(sigma: float, batch: int, frames: int, device) -> torch.Tensor:
    t = torch.full((batch, frames), 1000.0 * sigma, device=device)
    t[:, 0] = 0
    return t


def _randn(shape, generator, device, dtype) -> torch.Tensor:
    if isinstance(generator, (list, tuple)):
        return torch.stack([torch.randn(shape[1:], generator=g, device=device, dtype=dtype) for g in generator])
    return torch.randn(shape, generator=generator, device=device, dtype=dtype)


@torch.no_grad()
def sample(model: SkelWAM, obs: Observation, steps: Steps | None = None, use_cache: bool = True,
           generator: torch.Generator | list[torch.Generator] | None = None,
           keypoints: torch.Tensor | None = None, video_latents: torch.Tensor | None = None) -> Prediction:
    """Sample an action chunk with the intermediate video latents and keypoints.

    generator: one for the batch, or one per batch row (then each row's noise is independent of
    the batch it is in: the same observation gives the same sample at any batch size).
    keypoints: (B, T, 2, 21, 4) normalised future keypoints that replace the Keypoint Expert's
    (an oracle: the Action Expert acts on them; frame 0 is the observed ``obs.keypoints``);
    video_latents: (B, C, F', H', W') future latents that replace the Video Expert's (latent 0 is
    the observed ``obs.anchor_latent``)."""
    cfg, mot = model.cfg, model.mot
    steps = steps or Steps(cfg.flow.steps_video, cfg.flow.steps_keypoint, cfg.flow.steps_action)
    with_kp = cfg.condition.has_keypoints
    b, device, dtype = obs.anchor_latent.shape[0], obs.anchor_latent.device, obs.anchor_latent.dtype
    randn = lambda shape: _randn(shape, generator, device, dtype)

    context = mot.video.embed_text(obs.text)
    history = history_kv = None
    if with_kp:
        history = mot.keypoint_tokens(obs.history, torch.zeros(b, obs.history.shape[1], device=device),
                                      Stream.KP_HISTORY)
        history_kv = mot.run(None, history, None, record_kv=True)[2] if use_cache else None

    # V: G1 = {v^n, k^h}
    latents = randn((b, *cfg.latent_shape)) if video_latents is None else video_latents.to(dtype).clone()
    latents[:, :, :1] = obs.anchor_latent
    sigmas = model.video_flow.sigmas(steps.video).tolist() if video_latents is None else []
    for sigma, sigma_next in zip(sigmas[:-1], sigmas[1:]):
        tokens = mot.video_tokens(latents, _frame_t(sigma, b, latents.shape[2], device), Stream.VIDEO_NOISY)
        if use_cache and with_kp:
            hidden = mot.run(tokens, None, context, cache=history_kv)[0]
        else:
            hidden = mot.run(tokens, history, context)[0]
        latents = euler_step(latents, mot.video_velocity(hidden, tokens), sigma, sigma_next)
        latents[:, :, :1] = obs.anchor_latent

    expert = model.action_expert
    video_tokens = expert.encode_video(latents)
    if keypoints is not None:
        if not with_kp:
            raise ValueError(f"condition {cfg.condition.value} has no keypoint streams to override")
        keypoints = keypoints.to(dtype).clone()
        keypoints[:, 0] = obs.keypoints
    elif with_kp:
        keypoints = _sample_keypoints(model, latents, obs, context, steps.keypoint, use_cache, randn)

    # A: the Action Expert on (V, [K_h; K]); conditions encoded once
    keypoint_tokens = expert.encode_keypoints(None if keypoints is None else torch.cat([obs.history, keypoints], 1))
    actions = randn((b, cfg.clip.action_len, cfg.action.action_dim))
    sigmas = model.action_flow.sigmas(steps.action).tolist()
    for sigma, sigma_next in zip(sigmas[:-1], sigmas[1:]):
        t = torch.full((b,), 1000.0 * sigma, device=device)
        actions = euler_step(actions, expert.velocity(actions, t, video_tokens, keypoint_tokens),
                             sigma, sigma_next)
    return Prediction(actions=actions, video_latents=latents, keypoints=keypoints)


def _sample_keypoints(model: SkelWAM, latents, obs: Observation, context, n_steps: int, use_cache: bool, randn):
    """K: G2 = {v^c, k^n}, v^c = the sampled video, clean (t = 0). Returns (B, T, 2, 21, 4)."""
    cfg, mot = model.cfg, model.mot
    b, device = latents.shape[0], latents.device
    cond = mot.video_tokens(latents, torch.zeros(b, latents.shape[2], device=device), Stream.VIDEO_COND)
    cond_kv = mot.run(cond, None, context, record_kv=True)[2] if use_cache else None
    keypoints = randn((b, cfg.clip.num_frames, *cfg.keypoint_shape))
    keypoints[:, 0] = obs.keypoints
    sigmas = model.keypoint_flow.sigmas(n_steps).tolist()
    for sigma, sigma_next in zip(sigmas[:-1], sigmas[1:]):
        tokens = mot.keypoint_tokens(keypoints, _frame_t(sigma, b, keypoints.shape[1], device),
                                     Stream.KP_NOISY)
        if use_cache:
            hidden = mot.run(None, tokens, None, cache=cond_kv)[1]
        else:
            hidden = mot.run(cond, tokens, context)[1]
        keypoints = euler_step(keypoints, mot.keypoint_velocity(hidden, tokens), sigma, sigma_next)
        keypoints[:, 0] = obs.keypoints
    return keypoints
