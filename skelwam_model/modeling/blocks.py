"""Wan2.2 DiT building blocks, split at the attention so experts can share one joint attention.

Parameter names follow the original Wan checkpoint (``self_attn.q``, ``norm3``, ``ffn.0``,
``modulation``, ``head.head`` ...). Norms and adaLN modulation run in fp32 when the
activations are half precision, as in Wan; float64 stays float64 (equivalence tests).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .rope import apply_rope


def upcast_half(x: torch.Tensor) -> torch.Tensor:
    """fp16/bf16 -> fp32 (Wan's fp32 islands); other dtypes unchanged."""
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x


def sinusoidal_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Wan's time embedding: ``[cos, sin]`` of ``t * 10000 ** (-i / (dim/2))``, computed in float64.

    t: (...,) timesteps in [0, 1000] (or control steps) -> (..., dim) float64.
    """
    half = dim // 2
    freqs = torch.pow(10000.0, -torch.arange(half, dtype=torch.float64, device=t.device) / half)
    angles = t.to(torch.float64)[..., None] * freqs
    return torch.cat((angles.cos(), angles.sin()), dim=-1)


class RMSNorm(nn.Module):
    """RMS norm over the last axis with a learned weight (Wan ``WanRMSNorm``)."""

    def __init__(self, dim: int, eps: float = 1e-6):
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.ones(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = upcast_half(x)
        y = y * torch.rsqrt(y.pow(2).mean(dim=-1, keepdim=True) + self.eps)
        return (y * self.weight.to(y.dtype)).to(x.dtype)


class LayerNorm(nn.LayerNorm):
    """LayerNorm computed in fp32 for half-precision inputs (Wan ``WanLayerNorm``)."""

    def __init__(self, dim: int, eps: float = 1e-6, affine: bool = False):
        super().__init__(dim, eps=eps, elementwise_affine=affine)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = upcast_half(x)
        w = None if self.weight is None else self.weight.to(y.dtype)
        b = None if self.bias is None else self.bias.to(y.dtype)
        return F.layer_norm(y, self.normalized_shape, w, b, self.eps).to(x.dtype)


def attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor,
              mask: torch.Tensor | None = None) -> torch.Tensor:
    """Scaled dot-product attention. q: (B, Nq, h, hd), k/v: (B, Nk, h, hd), mask (Nq, Nk) bool.

    Returns (B, Nq, h * hd).
    """
    out = F.scaled_dot_product_attention(q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2),
                                         attn_mask=mask)       # (B, h, Nq, hd)
    return out.transpose(1, 2).flatten(2)


class SelfAttention(nn.Module):
    """q/k/v/o projections with qk RMSNorm across heads; the attention itself runs outside."""

    def __init__(self, dim: int, num_heads: int, head_dim: int, eps: float = 1e-6):
        super().__init__()
        inner = num_heads * head_dim
        self.num_heads, self.head_dim = num_heads, head_dim
        self.q = nn.Linear(dim, inner)
        self.k = nn.Linear(dim, inner)
        self.v = nn.Linear(dim, inner)
        self.o = nn.Linear(inner, dim)
        self.norm_q = RMSNorm(inner, eps)
        self.norm_k = RMSNorm(inner, eps)

    def qkv(self, x: torch.Tensor, cos: torch.Tensor | None, sin: torch.Tensor | None):
        """x: (B, N, dim) -> q, k, v each (B, N, heads, head_dim); RoPE on q, k when cos is given."""
        shape = (self.num_heads, self.head_dim)
        q = self.norm_q(self.q(x)).unflatten(-1, shape)
        k = self.norm_k(self.k(x)).unflatten(-1, shape)
        v = self.v(x).unflatten(-1, shape)
        if cos is not None:
            q, k = apply_rope(q, cos, sin), apply_rope(k, cos, sin)
        return q, k, v


class CrossAttention(SelfAttention):
    """Text cross-attention (Wan ``WanT2VCrossAttention``): queries from x, keys/values from context."""

    def forward(self, x: torch.Tensor, context: torch.Tensor,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        """x: (B, N, dim), context: (B, M, dim), mask: (N, M) bool or None -> (B, N, dim)."""
        shape = (self.num_heads, self.head_dim)
        q = self.norm_q(self.q(x)).unflatten(-1, shape)
        k = self.norm_k(self.k(context)).unflatten(-1, shape)
        v = self.v(context).unflatten(-1, shape)
        return self.o(attention(q, k, v, mask))


def feed_forward(dim: int, ffn_dim: int) -> nn.Sequential:
    """Linear - tanh-GELU - Linear (keys ``ffn.0``, ``ffn.2``)."""
    return nn.Sequential(nn.Linear(dim, ffn_dim), nn.GELU(approximate="tanh"), nn.Linear(ffn_dim, dim))


class DiTBlock(nn.Module):
    """One Wan DiT block: adaLN self-attention, optional text cross-attention, adaLN FFN."""

    def __init__(self, dim: int, ffn_dim: int, num_heads: int, head_dim: int, eps: float = 1e-6,
                 text_cross_attention: bool = True):
        super().__init__()
        self.norm1 = LayerNorm(dim, eps)
        self.self_attn = SelfAttention(dim, num_heads, head_dim, eps)
        if text_cross_attention:
            self.norm3 = LayerNorm(dim, eps, affine=True)
            self.cross_attn = CrossAttention(dim, num_heads, dim // num_heads, eps)
        self.norm2 = LayerNorm(dim, eps)
        self.ffn = feed_forward(dim, ffn_dim)
        self.modulation = nn.Parameter(torch.randn(1, 6, dim) / dim ** 0.5)
        self.has_text = text_cross_attention

    def modulate(self, t_mod: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """t_mod: (B, N, 6, dim) -> six (B, N, dim): shift/scale/gate for attention, then FFN."""
        return (self.modulation.to(upcast_half(t_mod).dtype)[None] + upcast_half(t_mod)).unbind(dim=2)

    def pre_attention(self, x: torch.Tensor, mod, cos, sin):
        """Modulated q, k, v of x (B, N, dim), each (B, N, heads, head_dim)."""
        shift, scale = mod[0], mod[1]
        h = (upcast_half(self.norm1(x)) * (1 + scale) + shift).to(x.dtype)
        return self.self_attn.qkv(h, cos, sin)

    def post_attention(self, x: torch.Tensor, attn_out: torch.Tensor, mod,
                       context: torch.Tensor | None) -> torch.Tensor:
        """Output projection + gated residual, text cross-attention, adaLN FFN. Returns (B, N, dim)."""
        x = (upcast_half(x) + upcast_half(self.self_attn.o(attn_out)) * mod[2]).to(x.dtype)
        if self.has_text and context is not None:
            x = x + self.cross_attn(self.norm3(x), context)
        h = (upcast_half(self.norm2(x)) * (1 + mod[4]) + mod[3]).to(x.dtype)
        return (upcast_half(x) + upcast_half(self.ffn(h)) * mod[5]).to(x.dtype)


class Head(nn.Module):
    """adaLN output head: ``head(norm(x) * (1 + scale) + shift)`` with ``(modulation + t_emb)``."""

    def __init__(self, dim: int, out_dim: int, eps: float = 1e-6):
        super().__init__()
        self.norm = LayerNorm(dim, eps)
        self.head = nn.Linear(dim, out_dim)
        self.modulation = nn.Parameter(torch.randn(1, 2, dim) / dim ** 0.5)

    def forward(self, x: torch.Tensor, t_emb: torch.Tensor) -> torch.Tensor:
        """x: (B, N, dim), t_emb: (B, N, dim) -> (B, N, out_dim)."""
        e = self.modulation.to(upcast_half(t_emb).dtype)[None] + upcast_half(t_emb)[:, :, None]  # (B, N, 2, dim)
        shift, scale = e.unbind(dim=2)
        return self.head((upcast_half(self.norm(x)) * (1 + scale) + shift).to(x.dtype))


def time_layers(freq_dim: int, dim: int) -> tuple[nn.Sequential, nn.Sequential]:
    """Wan's ``time_embedding`` (Linear-SiLU-Linear) and ``time_projection`` (SiLU-Linear to 6 dim)."""
    return (nn.Sequential(nn.Linear(freq_dim, dim), nn.SiLU(), nn.Linear(dim, dim)),
            nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim)))


def embed_time(time_embedding: nn.Module, time_projection: nn.Module, t: torch.Tensor,
               dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """Flow time t (...,) in [0, 1000] -> t_emb (..., dim) and t_mod (..., 6, dim).

    Returned in ``dtype``, or fp32 when ``dtype`` is half precision.
    """
    w = time_embedding[0].weight
    freq = sinusoidal_embedding(t, w.shape[1]).to(w.dtype)
    emb = time_embedding(freq)
    mod = time_projection(emb).unflatten(-1, (6, -1))
    out = upcast_half(torch.empty(0, dtype=dtype)).dtype
    return emb.to(out), mod.to(out)


def init_linear(module: nn.Module) -> None:
    """Wan's policy: xavier-uniform weights and zero biases on every Linear."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def normal_init(module: nn.Module, std: float = 0.02) -> None:
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, std=std)


def param_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


