"""Flow matching (Wan / Fast-WAM convention): tau = 0 is data, tau = 1 is noise, t = 1000 * tau.

``x_tau = (1 - tau) x + tau eps``, target velocity ``eps - x``. Training draws ``u ~ U(0, 1)``
and shifts it, ``tau = phi(u) = shift u / (1 + (shift - 1) u)``. The loss weight ``omega`` is
either Fast-WAM's Gaussian bump in t normalised on the scheduler's own shifted 1000-point grid
(0 at tau = 0 and tau = 1) or uniform (1 everywhere; :class:`LossWeighting`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .config import LossWeighting


def shift_time(u: torch.Tensor, shift: float) -> torch.Tensor:
    """phi(u) = shift * u / (1 + (shift - 1) * u); maps [0, 1] onto [0, 1], phi(0)=0, phi(1)=1."""
    return shift * u / (1 + (shift - 1) * u)


def _bump(t: torch.Tensor, num_train_timesteps: int) -> torch.Tensor:
    half = num_train_timesteps / 2
    return torch.exp(-2 * ((t - half) / num_train_timesteps) ** 2)


class FlowScheduler:
    """Shifted time sampling, loss weight omega(tau) and Euler sigmas for one shift."""

    def __init__(self, shift: float, num_train_timesteps: int = 1000,
                 weighting: LossWeighting = LossWeighting.BUMP):
        self.shift = float(shift)
        self.num_train_timesteps = num_train_timesteps
        self.weighting = LossWeighting(weighting)
        grid = num_train_timesteps * shift_time(
            torch.linspace(1, 0, num_train_timesteps + 1, dtype=torch.float64, device="cpu")[:-1], self.shift)
        y = _bump(grid, num_train_timesteps)
        self.weight_min = float(y.min())
        self.weight_norm = float((y - self.weight_min).mean())

    def sample_tau(self, batch: int, generator: torch.Generator | None = None,
                   device=None) -> torch.Tensor:
        """(B,) float32 shifted flow times in [0, 1]."""
        u = torch.rand(batch, generator=generator, device=device)
        return shift_time(u, self.shift)

    def timestep(self, tau: torch.Tensor) -> torch.Tensor:
        """The model's time input t = 1000 * tau."""
        return tau * self.num_train_timesteps

    def loss_weight(self, tau: torch.Tensor) -> torch.Tensor:
        """omega(tau), same shape as tau; E[omega] = 1 under this scheduler's sampling."""
        if self.weighting is LossWeighting.UNIFORM:
            return torch.ones_like(tau)
        y = _bump(self.timestep(tau.to(torch.float64)), self.num_train_timesteps)
        return ((y - self.weight_min) / self.weight_norm).to(tau.dtype)

    def sigmas(self, steps: int) -> torch.Tensor:
        """(steps + 1,) float64 Euler grid phi(linspace(1, 0, steps + 1)): from 1 (noise) to 0."""
        return shift_time(torch.linspace(1, 0, steps + 1, dtype=torch.float64), self.shift)


def add_noise(x: torch.Tensor, noise: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """x_tau = (1 - tau) x + tau noise; tau broadcasts from the left (B,) or any prefix shape."""
    tau = tau.reshape(tau.shape + (1,) * (x.ndim - tau.ndim)).to(x.dtype)
    return (1 - tau) * x + tau * noise


def euler_step(x: torch.Tensor, velocity: torch.Tensor, sigma: float, sigma_next: float) -> torch.Tensor:
    """x <- x + v * (sigma_next - sigma)."""
    return x + velocity * (sigma_next - sigma)


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per-sample ``sum(M * values) / max(1, sum(M))`` over all but the batch axis -> (B,)."""
    mask = mask.to(values.dtype).expand_as(values)
    num = (values * mask).flatten(1).sum(1)
    return num / mask.flatten(1).sum(1).clamp(min=1)


@dataclass(frozen=True)
class LossTerms:
    """Scalar losses; ``total`` is the weighted sum the optimiser minimises."""

    total: torch.Tensor
    video: torch.Tensor
    keypoint: torch.Tensor
    action: torch.Tensor

    def as_floats(self) -> dict[str, float]:
        return {k: float(getattr(self, k).detach()) for k in ("total", "video", "keypoint", "action")}


def video_loss(pred: torch.Tensor, target: torch.Tensor, frame_mask: torch.Tensor,
               weight: torch.Tensor) -> torch.Tensor:
    """L_V. pred, target: (B, C, F', H', W'); frame_mask: (B, F') bool (anchor and padding False);
    weight: (B,) omega_v. MSE over C, H, W, masked mean over frames, times omega, batch mean.
    """
    per_frame = (pred.float() - target.float()).pow(2).mean(dim=(1, 3, 4))   # (B, F')
    return (masked_mean(per_frame, frame_mask) * weight).mean()


def keypoint_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                  weight: torch.Tensor) -> torch.Tensor:
    """L_K. pred, target, mask: (B, T, 2, 21, 4) (mask bool/float); weight (B,) omega_k."""
    err = (pred.float() - target.float()).pow(2)
    return (masked_mean(err, mask) * weight).mean()


def action_loss(pred: torch.Tensor, target: torch.Tensor, step_mask: torch.Tensor,
                weight: torch.Tensor) -> torch.Tensor:
    """L_a. pred, target: (B, L, d_a); step_mask: (B, L) bool valid steps; weight (B,) omega_a."""
    err = (pred.float() - target.float()).pow(2)
    return (masked_mean(err, step_mask[..., None]) * weight).mean()


def keypoint_loss_mask(target_keypoints: torch.Tensor, frame_valid: torch.Tensor) -> torch.Tensor:
    """Mask for L_K: frames >= 1 that are valid; u, v, d also need GT m > 0; m needs frame validity.

    target_keypoints: (B, T, 2, 21, 4) normalised (m = +-0.5); frame_valid (B, T) bool
    -> (B, T, 2, 21, 4) bool.
    """
    frames = frame_valid.clone()
    frames[:, 0] = False                                                  # the clean anchor
    frames = frames[:, :, None, None, None]
    point = target_keypoints[..., 3:4] > 0
    coords = frames & point
    return torch.cat([coords.expand(*coords.shape[:-1], 3), frames.expand_as(point)], dim=-1)
