"""3-D rotary position embedding (Wan convention) at float positions.

A head of ``hd`` dims is split into a time band and two spatial bands of ``t, h, w`` real dims
(``h = w = 2 * (hd // 6)``, ``t = hd - 2h``: 44/42/42 for hd = 128). Each band rotates adjacent
pairs ``(x[2i], x[2i+1])`` by ``pos * theta ** (-2i / band)``. Positions are floats, so keypoint
tokens can sit at fractional latent-frame positions ``i / 4``.
"""

from __future__ import annotations

import torch

from skelpipe.skeleton import NUM_HANDS


def band_sizes(head_dim: int) -> tuple[int, int, int]:
    """(t, h, w) real dims of the three RoPE bands."""
    hw = 2 * (head_dim // 6)
    return head_dim - 2 * hw, hw, hw


def rope_angles(positions: torch.Tensor, head_dim: int, theta: float = 10000.0) -> torch.Tensor:
    """Rotation angles of every rotary pair.

    positions: (N, 3) float (time, row, col) -> (N, head_dim / 2) float64 radians.
    """
    positions = positions.to(torch.float64)
    bands = []
    for axis, size in enumerate(band_sizes(head_dim)):
        inv_freq = theta ** (-torch.arange(0, size, 2, dtype=torch.float64, device=positions.device) / size)
        bands.append(positions[:, axis:axis + 1] * inv_freq)                         # (N, size/2)
    return torch.cat(bands, dim=1)


def rope_cos_sin(positions: torch.Tensor, head_dim: int, theta: float = 10000.0,
                 dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """(cos, sin), each (N, head_dim / 2) in ``dtype``."""
    angles = rope_angles(positions, head_dim, theta)
    return angles.cos().to(dtype), angles.sin().to(dtype)


def apply_rope(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate adjacent pairs. x: (B, N, heads, hd); cos, sin: (N, hd / 2). Returns x's shape/dtype."""
    pairs = x.unflatten(-1, (-1, 2))                       # (B, N, heads, hd/2, 2)
    a, b = pairs[..., 0], pairs[..., 1]
    c, s = cos[:, None, :].to(x.dtype), sin[:, None, :].to(x.dtype)   # (N, 1, hd/2)
    return torch.stack((a * c - b * s, a * s + b * c), dim=-1).flatten(-2)


def video_positions(frames: int, rows: int, cols: int, device=None) -> torch.Tensor:
    """Integer (l, row, col) positions of a patchified latent clip, (F*R*C, 3) float, (f, h, w) order."""
    grid = torch.meshgrid(torch.arange(frames), torch.arange(rows), torch.arange(cols), indexing="ij")
    return torch.stack(grid, dim=-1).reshape(-1, 3).to(device=device, dtype=torch.float64)


def keypoint_positions(frame_indices: torch.Tensor, temporal_compression: int = 4) -> torch.Tensor:
    """Temporal-RoPE positions of hand tokens: ``(i / 4, 0, 0)`` for each frame, both hands.

    frame_indices: (T,) keypoint frame index (negative for history) -> (2T, 3) float, token order
    ``2 * frame + hand``.
    """
    t = frame_indices.to(torch.float64).repeat_interleave(NUM_HANDS) / temporal_compression
    return torch.stack((t, torch.zeros_like(t), torch.zeros_like(t)), dim=-1)
