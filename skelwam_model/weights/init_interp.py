"""Keypoint-Expert initialisation by interpolating Video-Expert parameters (Fast-WAM's rule).

For every destination tensor with a same-named source tensor: copy when shapes match; else
resample each mismatched axis in turn with linear interpolation (``align_corners=True``, fp32)
and, when the last axis changed and ``ndim >= 2``, multiply by ``sqrt(d_src_last / d_tgt_last)``
so a matmul over the shrunk input axis keeps its output variance. New tensors keep their init.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

#: Keypoint-Expert tensors that are new (never taken from the Video Expert).
NEW_PREFIXES = ("keypoint_encoder.", "hand_embedding", "role_embedding", "head.head.")

POLICY = "sequential_1d_linear_align_corners_true"


@dataclass
class InterpReport:
    """What ``interpolate_state_dict`` did, key by key."""

    policy: str = POLICY
    copied: list[str] = field(default_factory=list)
    resampled: dict[str, dict] = field(default_factory=dict)   # key -> {src, dst, alpha}
    new: list[str] = field(default_factory=list)
    unused_source: list[str] = field(default_factory=list)

    def summary(self) -> str:
        return (f"{self.policy}: {len(self.copied)} copied, {len(self.resampled)} resampled, "
                f"{len(self.new)} new, {len(self.unused_source)} source tensors unused")


def resample_axis(x: torch.Tensor, axis: int, size: int) -> torch.Tensor:
    """Linearly resample one axis of x to ``size`` (align_corners=True), in fp32 (float64 kept)."""
    work = x if x.dtype == torch.float64 else x.float()
    moved = work.movedim(axis, -1)
    flat = moved.reshape(-1, 1, moved.shape[-1])                         # (rows, 1, n)
    out = F.interpolate(flat, size=size, mode="linear", align_corners=True)
    return out.reshape(*moved.shape[:-1], size).movedim(-1, axis)


def resample_tensor(src: torch.Tensor, shape: tuple[int, ...]) -> tuple[torch.Tensor, float]:
    """Resample ``src`` to ``shape`` axis by axis; returns (tensor in src dtype, alpha applied)."""
    if src.ndim != len(shape):
        raise ValueError(f"cannot resample {tuple(src.shape)} to {tuple(shape)}: rank differs")
    out = src
    for axis, size in enumerate(shape):
        if out.shape[axis] != size:
            out = resample_axis(out, axis, size)
    alpha = 1.0
    if src.ndim >= 2 and src.shape[-1] != shape[-1]:
        alpha = math.sqrt(src.shape[-1] / shape[-1])
        out = out * alpha
    return out.to(src.dtype), alpha


def interpolate_state_dict(src_sd: dict[str, torch.Tensor], dst_model: nn.Module,
                           new_prefixes: tuple[str, ...] = NEW_PREFIXES):
    """Build a state dict for ``dst_model`` from a wider source (the Video Expert's state dict).

    Pure: neither input is modified. Returns (state dict for ``dst_model.load_state_dict``, report).
    """
    report = InterpReport()
    out: dict[str, torch.Tensor] = {}
    dst_sd = dst_model.state_dict()
    for key, dst in dst_sd.items():
        src = src_sd.get(key)
        if key.startswith(new_prefixes) or src is None:
            out[key] = dst.clone()
            report.new.append(key)
        elif tuple(src.shape) == tuple(dst.shape):
            out[key] = src.detach().clone().to(dst.dtype)
            report.copied.append(key)
        else:
            value, alpha = resample_tensor(src.detach(), tuple(dst.shape))
            out[key] = value.to(dst.dtype)
            report.resampled[key] = {"src": list(src.shape), "dst": list(dst.shape), "alpha": alpha}
    report.unused_source = sorted(k for k in src_sd if k not in dst_sd or k.startswith(new_prefixes))
    return out, report


def init_keypoint_expert(mot) -> InterpReport:
    """Initialise ``mot.keypoint`` in place from ``mot.video`` (in memory, no file)."""
    sd, report = interpolate_state_dict(mot.video.state_dict(), mot.keypoint)
    mot.keypoint.load_state_dict(sd)
    return report
