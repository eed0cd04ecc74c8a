"""The causal Action Expert: noisy action chunk + (V_t, K_t) -> action flow velocity.

It never sees MoT hidden states: video latents go through a frozen copy of the MoT's patch
projection P_v, keypoints through its own encoder, and both inputs are detached, so the action
loss cannot reach the MoT. Each action step j attends only to actions j' <= j, keypoint frames
with ``s * (i - n) <= j`` (n = ``action.keypoint_lookahead``, 0 in the paper) and latent frames
whose time stamp is ``<= j``. Without keypoint streams (conditions ``overlay`` / ``rgb``) there
is no keypoint encoder and no keypoint cross-attention.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from skelpipe.skeleton import NUM_HANDS

from .blocks import (
    CrossAttention,
    Head,
    LayerNorm,
    SelfAttention,
    attention,
    embed_time,
    feed_forward,
    init_linear,
    sinusoidal_embedding,
    time_layers,
    upcast_half,
)
from .config import KEYPOINT_VALUES_PER_HAND, SkelWAMConfig
from .masks import action_keypoint_mask, action_self_mask, action_video_mask, keypoint_frames


class ActionBlock(nn.Module):
    """Causal action self-attn (adaLN, gated) -> causal video cross-attn -> gated causal keypoint
    cross-attn (zero-init tanh gate per channel; absent without keypoints) -> adaLN FFN (gated)."""

    def __init__(self, dim: int, ffn_dim: int, num_heads: int, eps: float = 1e-6, with_keypoints: bool = True):
        super().__init__()
        head_dim = dim // num_heads
        self.modulation = nn.Parameter(torch.randn(1, 6, dim) / dim ** 0.5)
        self.norm1 = LayerNorm(dim, eps)
        self.self_attn = SelfAttention(dim, num_heads, head_dim, eps)
        self.norm_video = LayerNorm(dim, eps, affine=True)
        self.video_attn = CrossAttention(dim, num_heads, head_dim, eps)
        self.with_keypoints = with_keypoints
        if with_keypoints:
            self.norm_keypoint = LayerNorm(dim, eps, affine=True)
            self.keypoint_attn = CrossAttention(dim, num_heads, head_dim, eps)
            self.keypoint_gate = nn.Parameter(torch.zeros(dim))
        self.norm2 = LayerNorm(dim, eps)
        self.ffn = feed_forward(dim, ffn_dim)

    def forward(self, x, t_mod, video, keypoints, masks):
        """x: (B, L, D); t_mod: (B, 1, 6, D); video: (B, Nv, D); keypoints: (B, Nk, D);
        masks: (self (L, L), video (L, Nv), keypoint (L, Nk)) bool; keypoints and its mask are
        None without keypoints. Returns (B, L, D)."""
        mod = upcast_half(self.modulation)[None] + upcast_half(t_mod)                   # fp32 for half inputs
        shift1, scale1, gate1, shift2, scale2, gate2 = mod.unbind(dim=2)
        h = (upcast_half(self.norm1(x)) * (1 + scale1) + shift1).to(x.dtype)
        q, k, v = self.self_attn.qkv(h, None, None)
        x = (upcast_half(x) + upcast_half(self.self_attn.o(attention(q, k, v, masks[0]))) * gate1).to(x.dtype)
        x = x + self.video_attn(self.norm_video(x), video, masks[1])
        if self.with_keypoints:
            gate = torch.tanh(self.keypoint_gate).to(x.dtype)
            x = x + gate * self.keypoint_attn(self.norm_keypoint(x), keypoints, masks[2])
        h = (upcast_half(self.norm2(x)) * (1 + scale2) + shift2).to(x.dtype)
        return (upcast_half(x) + upcast_half(self.ffn(h)) * gate2).to(x.dtype)


class ActionExpert(nn.Module):
    """Two causal blocks over action tokens, conditioned on video latents and keypoints."""

    def __init__(self, cfg: SkelWAMConfig, video_patch_embedding: nn.Conv3d):
        super().__init__()
        a = cfg.action
        self.cfg = cfg
        self.video_patch_embedding = copy.deepcopy(video_patch_embedding).requires_grad_(False)
        self.video_proj = nn.Linear(cfg.video.dim, a.dim)
        self.video_patch_pos = nn.Parameter(torch.zeros(cfg.tokens_per_latent_frame, a.dim))
        self.action_encoder = nn.Linear(a.action_dim, a.dim)
        self.with_keypoints = cfg.condition.has_keypoints
        if self.with_keypoints:
            self.keypoint_encoder = nn.Linear(KEYPOINT_VALUES_PER_HAND, a.dim)
            self.hand_embedding = nn.Parameter(torch.zeros(NUM_HANDS, a.dim))
            self.register_buffer("mask_keypoint", action_keypoint_mask(cfg), persistent=False)
            self.register_buffer("keypoint_frames", keypoint_frames(cfg), persistent=False)
        self.time_embedding, self.time_projection = time_layers(a.freq_dim, a.dim)
        self.blocks = nn.ModuleList(ActionBlock(a.dim, a.ffn_dim, a.num_heads, a.eps, self.with_keypoints)
                                    for _ in range(a.num_blocks))
        self.head = Head(a.dim, a.action_dim, a.eps)
        self.register_buffer("mask_self", action_self_mask(cfg.clip.action_len), persistent=False)
        self.register_buffer("mask_video", action_video_mask(cfg), persistent=False)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Xavier Linears; N(0, 0.02) embeddings; zero output Linear (initial velocity 0)."""
        init_linear(self)
        nn.init.normal_(self.video_patch_pos, std=0.02)
        if self.with_keypoints:
            nn.init.normal_(self.hand_embedding, std=0.02)
        nn.init.zeros_(self.head.head.weight)

    @torch.no_grad()
    def copy_video_projection(self, patch_embedding: nn.Conv3d) -> None:
        """Refresh the frozen P_v copy from the MoT's: before the action stage of cotraining (the
        co-trained P_v) and after every joint step (so it follows the P_v the MoT is learning)."""
        for dst, src in zip(self.video_patch_embedding.parameters(), patch_embedding.parameters()):
            dst.copy_(src)

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def _control_time(self, steps: torch.Tensor, dtype) -> torch.Tensor:
        """Sinusoidal embedding (N, D) of control-step times (N,)."""
        return sinusoidal_embedding(steps, self.cfg.action.dim).to(dtype)

    def encode_video(self, latents: torch.Tensor) -> torch.Tensor:
        """(B, C, F', H', W') latents -> (B, F' * h * w, D) tokens (frozen P_v, no gradient to input)."""
        with torch.no_grad():
            x = self.video_patch_embedding(latents.detach()).flatten(2).transpose(1, 2)  # (B, Nv, Dv)
        x = self.video_proj(x.to(self.video_proj.weight.dtype))
        per_frame = self.cfg.tokens_per_latent_frame
        stamps = torch.tensor(self.cfg.latent_frame_times, device=x.device).repeat_interleave(per_frame)
        pos = self.video_patch_pos.repeat(self.cfg.clip.latent_frames, 1)                 # (Nv, D)
        return x + pos + self._control_time(stamps, x.dtype)

    def encode_keypoints(self, keypoints: torch.Tensor | None) -> torch.Tensor | None:
        """(B, H + T, 2, 21, 4) history (frames -(H-1)..0) then prediction frames (0..T-1) ->
        (B, 2(H + T), D); None without keypoints."""
        if not self.with_keypoints:
            return None
        x = self.keypoint_encoder(keypoints.detach().flatten(-2)) + self.hand_embedding   # (B, F, 2, D)
        x = x + self._control_time(self.cfg.clip.stride * self.keypoint_frames, x.dtype)[:, None]
        return x.flatten(1, 2)

    def forward(self, noisy_actions: torch.Tensor, t: torch.Tensor, video_latents: torch.Tensor,
                keypoints: torch.Tensor) -> torch.Tensor:
        """Action velocity.

        noisy_actions: (B, L, d_a); t: (B,) flow time in [0, 1000]; video_latents:
        (B, C, F', H', W'); keypoints: (B, H + T, 2, 21, 4) normalised (None without keypoints).
        Returns (B, L, d_a).
        """
        video = self.encode_video(video_latents)
        keypoints = self.encode_keypoints(keypoints)
        return self.velocity(noisy_actions, t, video, keypoints)

    def velocity(self, noisy_actions, t, video_tokens, keypoint_tokens) -> torch.Tensor:
        """Same as forward on already-encoded conditions (the sampler encodes them once)."""
        x = self.action_encoder(noisy_actions)                                  # (B, L, D)
        steps = torch.arange(noisy_actions.shape[1], device=x.device)
        x = x + self._control_time(steps, x.dtype)
        t_emb, t_mod = embed_time(self.time_embedding, self.time_projection, t, x.dtype)  # (B, D), (B, 6, D)
        masks = (self.mask_self, self.mask_video, self.mask_keypoint if self.with_keypoints else None)
        for block in self.blocks:
            x = block(x, t_mod[:, None], video_tokens, keypoint_tokens, masks)
        return self.head(x, t_emb[:, None])
