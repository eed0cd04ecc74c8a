"""The two MoT experts: the Video Expert (Wan2.2 DiT) and the Keypoint Expert.

The Video Expert's parameter names are those of the original Wan2.2 checkpoint
(``patch_embedding``, ``text_embedding.0/2``, ``time_embedding.0/2``, ``time_projection.1``,
``blocks.N.*``, ``head.head``, ``head.modulation``); ``role_embedding`` is new (zero-init).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from skelpipe.skeleton import NUM_HANDS

from .blocks import DiTBlock, Head, embed_time, init_linear, time_layers
from .config import KEYPOINT_VALUES_PER_HAND, SkelWAMConfig

VIDEO_NOISY_ROLE, VIDEO_COND_ROLE = 0, 1
KP_HISTORY_ROLE, KP_NOISY_ROLE = 0, 1


class VideoExpert(nn.Module):
    """Wan2.2-TI2V DiT with per-token adaLN time modulation and text cross-attention."""

    def __init__(self, cfg: SkelWAMConfig):
        super().__init__()
        v = cfg.video
        self.cfg = cfg
        self.patch_embedding = nn.Conv3d(v.latent_channels, v.dim, kernel_size=v.patch, stride=v.patch)
        self.text_embedding = nn.Sequential(nn.Linear(v.text_dim, v.dim), nn.GELU(approximate="tanh"),
                                            nn.Linear(v.dim, v.dim))
        self.time_embedding, self.time_projection = time_layers(v.freq_dim, v.dim)
        self.blocks = nn.ModuleList(
            DiTBlock(v.dim, v.ffn_dim, v.num_heads, v.head_dim, v.eps, text_cross_attention=True)
            for _ in range(v.num_layers))
        self.head = Head(v.dim, v.latent_channels * math.prod(v.patch), v.eps)
        if v.role_embedding:
            self.role_embedding = nn.Parameter(torch.zeros(2, v.dim))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Wan's init: xavier Linears, N(0, 0.02) for text/time embeddings, zero output head."""
        init_linear(self)
        nn.init.xavier_uniform_(self.patch_embedding.weight.flatten(1))
        nn.init.zeros_(self.patch_embedding.bias)
        for seq in (self.text_embedding, self.time_embedding):
            for m in seq:
                if isinstance(m, nn.Linear):
                    nn.init.normal_(m.weight, std=0.02)
        nn.init.zeros_(self.head.head.weight)

    def embed_latents(self, latents: torch.Tensor, role: int) -> torch.Tensor:
        """(B, C, F', H', W') latents -> (B, F' * h * w, dim) tokens in (f, h, w) order."""
        x = self.patch_embedding(latents).flatten(2).transpose(1, 2)      # (B, N, dim)
        if hasattr(self, "role_embedding"):
            x = x + self.role_embedding[role].to(x.dtype)
        return x

    def embed_text(self, text: torch.Tensor) -> torch.Tensor:
        """(B, L, text_dim) T5 embeddings -> (B, L, dim) cross-attention context."""
        return self.text_embedding(text)

    def embed_time(self, frame_t: torch.Tensor, dtype: torch.dtype):
        """(B, F') per-latent-frame t -> t_emb (B, N, dim), t_mod (B, N, 6, dim) per token."""
        emb, mod = embed_time(self.time_embedding, self.time_projection, frame_t, dtype)
        per_frame = self.cfg.tokens_per_latent_frame
        return emb.repeat_interleave(per_frame, dim=1), mod.repeat_interleave(per_frame, dim=1)

    def unpatchify(self, out: torch.Tensor) -> torch.Tensor:
        """(B, N, C * p * q * r) head output -> (B, C, F', H', W') (Wan's (p, q, r, c) layout)."""
        f, h, w = self.cfg.grid
        p, q, r = self.cfg.video.patch
        x = out.reshape(out.shape[0], f, h, w, p, q, r, -1)               # (B, f, h, w, p, q, r, C)
        x = x.permute(0, 7, 1, 4, 2, 5, 3, 6)                              # (B, C, f, p, h, q, w, r)
        return x.reshape(out.shape[0], -1, f * p, h * q, w * r)


class KeypointExpert(nn.Module):
    """Hand-level keypoint encoder + Wan blocks at keypoint width (no text) + keypoint head."""

    def __init__(self, cfg: SkelWAMConfig):
        super().__init__()
        v, k = cfg.video, cfg.keypoint
        self.cfg = cfg
        self.keypoint_encoder = nn.Linear(KEYPOINT_VALUES_PER_HAND, k.dim)          # P_k
        self.hand_embedding = nn.Parameter(torch.zeros(NUM_HANDS, k.dim))           # e_hand
        self.role_embedding = nn.Parameter(torch.zeros(2, k.dim))                   # e_role
        self.time_embedding, self.time_projection = time_layers(v.freq_dim, k.dim)
        self.blocks = nn.ModuleList(
            DiTBlock(k.dim, k.ffn_dim, v.num_heads, v.head_dim, v.eps, text_cross_attention=False)
            for _ in range(v.num_layers))
        self.head = Head(k.dim, KEYPOINT_VALUES_PER_HAND, v.eps)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        init_linear(self)
        for m in self.time_embedding:
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, std=0.02)
        nn.init.normal_(self.hand_embedding, std=0.02)
        nn.init.normal_(self.role_embedding, std=0.02)
        if self.cfg.keypoint.zero_init_head:
            nn.init.zeros_(self.head.head.weight)

    def embed_keypoints(self, keypoints: torch.Tensor, role: int) -> torch.Tensor:
        """(B, T, 2, 21, 4) -> (B, 2T, dim): ``P_k(k) + e_hand + e_role``, token ``2 * frame + hand``."""
        x = self.keypoint_encoder(keypoints.flatten(-2))                    # (B, T, 2, dim)
        x = x + self.hand_embedding.to(x.dtype) + self.role_embedding[role].to(x.dtype)
        return x.flatten(1, 2)                                              # (B, 2T, dim)

    def embed_time(self, frame_t: torch.Tensor, dtype: torch.dtype):
        """(B, T) per-frame t -> t_emb (B, 2T, dim), t_mod (B, 2T, 6, dim); hands share a time."""
        emb, mod = embed_time(self.time_embedding, self.time_projection, frame_t, dtype)
        return emb.repeat_interleave(NUM_HANDS, dim=1), mod.repeat_interleave(NUM_HANDS, dim=1)

    def unembed(self, out: torch.Tensor) -> torch.Tensor:
        """(B, 2T, 84) head output -> (B, T, 2, 21, 4)."""
        return out.unflatten(1, (-1, NUM_HANDS)).unflatten(-1, self.cfg.keypoint_shape[1:])
