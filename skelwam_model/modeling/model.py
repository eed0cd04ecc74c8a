"""Skel-WAM: the MoT, the Action Expert and the three flows; ``losses(batch)`` for training.

Batch dict (all torch tensors, keypoints normalised with ``skelpipe.keypoints.normalise``):

- ``video_latents``    (B, C, F', H', W') clean normalised VAE latents; latent 0 is the anchor
- ``keypoints``        (B, T, 2, 21, 4)   clip keypoints; frame 0 is the current anchor k_0
- ``keypoint_history`` (B, H, 2, 21, 4)   frames before the anchor
- ``text``             (B, L, text_dim)   zero-padded T5 embeddings
- optional ``latent_valid`` (B, F') bool, ``keypoint_valid`` (B, T) bool (default all valid)
- optional ``actions`` (B, L_a, d_a) and ``action_valid`` (B, L_a) bool (robot clips only;
  human clips in a mixed batch have ``action_valid`` all False)

The config's ``condition`` decides which streams exist: without keypoint streams (``overlay``,
``rgb``) the keypoint entries are not read, L_K is 0 and no keypoint parameter exists.
"""

from __future__ import annotations

import enum

import torch
from torch import nn

from .action_expert import ActionExpert
from .config import SkelWAMConfig
from .flow import FlowScheduler, LossTerms, action_loss, add_noise, keypoint_loss, keypoint_loss_mask, video_loss
from .mot import MoT, MoTInputs


class TrainMode(enum.Enum):
    """Which experts a step trains."""

    JOINT = "joint"      # robot-only: L_V + 2 L_K + 2 L_a, one optimiser over everything
    MOT = "mot"          # co-training stage 1 (human + robot): L_V + 2 L_K
    ACTION = "action"    # stage 2: frozen MoT, L_a only


class SkelWAM(nn.Module):
    """The whole model. ``mot`` and ``action_expert`` are the trainable parts."""

    def __init__(self, cfg: SkelWAMConfig):
        super().__init__()
        self.cfg = cfg
        self.mot = MoT(cfg)
        self.action_expert = ActionExpert(cfg, self.mot.video.patch_embedding)
        f = cfg.flow
        self.video_flow = FlowScheduler(f.shift_video, f.num_train_timesteps, f.weighting_video)
        self.keypoint_flow = FlowScheduler(f.shift_keypoint, f.num_train_timesteps, f.weighting_keypoint)
        self.action_flow = FlowScheduler(f.shift_action, f.num_train_timesteps, f.weighting_action)

    def check_batch(self, batch: dict[str, torch.Tensor]) -> None:
        """Raise ValueError naming the first key whose shape does not fit the config."""
        cfg = self.cfg
        b = batch["video_latents"].shape[0]
        expected = {"video_latents": (b, *cfg.latent_shape),
                    "latent_valid": (b, cfg.clip.latent_frames),
                    "actions": (b, cfg.clip.action_len, cfg.action.action_dim),
                    "action_valid": (b, cfg.clip.action_len)}
        if cfg.condition.has_keypoints:
            expected |= {"keypoints": (b, cfg.clip.num_frames, *cfg.keypoint_shape),
                         "keypoint_history": (b, cfg.clip.history, *cfg.keypoint_shape),
                         "keypoint_valid": (b, cfg.clip.num_frames)}
            for key in ("keypoints", "keypoint_history"):
                if key not in batch:
                    raise ValueError(f"batch has no {key!r} (condition {cfg.condition.value} needs keypoints)")
        for key, shape in expected.items():
            if key in batch and tuple(batch[key].shape) != shape:
                raise ValueError(f"batch[{key!r}] has shape {tuple(batch[key].shape)}, expected {shape}")
        text = batch["text"]
        if text.ndim != 3 or text.shape[0] != b or text.shape[2] != cfg.video.text_dim:
            raise ValueError(f"batch['text'] has shape {tuple(text.shape)}, expected ({b}, L, {cfg.video.text_dim})")

    def losses(self, batch: dict[str, torch.Tensor], mode: TrainMode = TrainMode.JOINT,
               generator: torch.Generator | None = None) -> LossTerms:
        """The three flow-matching losses of one batch and their weighted total."""
        self.check_batch(batch)
        f = self.cfg.flow
        with_kp = self.cfg.condition.has_keypoints
        z = batch["video_latents"]
        kp, hist = (batch["keypoints"], batch["keypoint_history"]) if with_kp else (None, None)
        b, device = z.shape[0], z.device
        zero = z.new_zeros(())
        loss_v = loss_k = loss_a = zero

        z_cond, t_cond = self._condition_video(z, generator)
        if mode is not TrainMode.ACTION:
            tau_v = self.video_flow.sample_tau(b, generator, device)
            tau_k = self.keypoint_flow.sample_tau(b, generator, device) if with_kp else None
            noise_v = _randn_like(z, generator)
            noise_k = _randn_like(kp, generator) if with_kp else None
            z_noisy = add_noise(z, noise_v, tau_v)
            z_noisy[:, :, 0] = z[:, :, 0]                                     # clean anchor latent
            inputs = MoTInputs(video_noisy=z_noisy, text=batch["text"],
                               video_noisy_t=_frame_times(self.video_flow.timestep(tau_v), z.shape[2]))
            if with_kp:
                kp_noisy = add_noise(kp, noise_k, tau_k)
                kp_noisy[:, 0] = kp[:, 0]                                     # clean anchor frame
                inputs = MoTInputs(**{**inputs.__dict__, "video_cond": z_cond, "video_cond_t": t_cond,
                                      "kp_history": hist, "kp_noisy": kp_noisy,
                                      "kp_noisy_t": _frame_times(self.keypoint_flow.timestep(tau_k), kp.shape[1])})
            out = self.mot(inputs)
            latent_valid = batch.get("latent_valid", torch.ones(z.shape[0], z.shape[2], dtype=torch.bool,
                                                                device=device)).clone()
            latent_valid[:, 0] = False
            loss_v = video_loss(out.video, noise_v - z, latent_valid, self.video_flow.loss_weight(tau_v))
            if with_kp:
                kp_valid = batch.get("keypoint_valid", torch.ones(kp.shape[:2], dtype=torch.bool, device=device))
                loss_k = keypoint_loss(out.keypoints, noise_k - kp, keypoint_loss_mask(kp, kp_valid),
                                       self.keypoint_flow.loss_weight(tau_k))

        if mode is not TrainMode.MOT and "actions" in batch:
            actions = batch["actions"]
            valid = batch.get("action_valid", torch.ones(actions.shape[:2], dtype=torch.bool, device=device))
            tau_a = self.action_flow.sample_tau(b, generator, device)
            noise_a = _randn_like(actions, generator)
            video = z_cond if f.action_video_from_condition else z
            keypoints = torch.cat([hist, kp], dim=1) if with_kp else None     # (B, H + T, 2, 21, 4)
            pred = self.action_expert(add_noise(actions, noise_a, tau_a), self.action_flow.timestep(tau_a),
                                      video, keypoints)
            loss_a = action_loss(pred, noise_a - actions, valid, self.action_flow.loss_weight(tau_a))

        total = f.weight_video * loss_v + f.weight_keypoint * loss_k + f.weight_action * loss_a
        return LossTerms(total=total, video=loss_v, keypoint=loss_k, action=loss_a)

    def _condition_video(self, z: torch.Tensor, generator):
        """v^c: with p = cond_noise_prob, noise level sigma_c ~ U(0, cond_noise_max); anchor clean.

        Returns latents (B, C, F', H', W') and per-frame t (B, F') = 1000 sigma_c (0 on the anchor).
        """
        f = self.cfg.flow
        b = z.shape[0]
        noised = torch.rand(b, generator=generator, device=z.device) < f.cond_noise_prob
        sigma = noised * f.cond_noise_max * torch.rand(b, generator=generator, device=z.device)
        z_cond = add_noise(z, _randn_like(z, generator), sigma)
        z_cond[:, :, 0] = z[:, :, 0]
        return z_cond, _frame_times(self.video_flow.timestep(sigma), z.shape[2])

    def trainable_parameters(self, mode: TrainMode = TrainMode.JOINT) -> list[nn.Parameter]:
        """The parameters an optimiser should update in ``mode`` (the frozen P_v copy never)."""
        parts = {TrainMode.JOINT: (self.mot, self.action_expert), TrainMode.MOT: (self.mot,),
                 TrainMode.ACTION: (self.action_expert,)}[mode]
        return [p for part in parts for p in part.parameters() if p.requires_grad]

    def start_action_stage(self) -> None:
        """Co-training stage 2: freeze the MoT and copy its (co-trained) P_v into the Action Expert."""
        self.mot.requires_grad_(False)
        self.action_expert.copy_video_projection(self.mot.video.patch_embedding)

    def load_wan(self, checkpoint_dir) -> dict:
        """Load the Wan2.2 checkpoint into the Video Expert, interpolate the Keypoint Expert from it
        and refresh the Action Expert's frozen P_v copy. Returns both reports."""
        from ..weights.init_interp import init_keypoint_expert
        from ..weights.wan_io import load_wan_checkpoint
        load_report = load_wan_checkpoint(self.mot.video, checkpoint_dir)
        interp_report = init_keypoint_expert(self.mot) if self.mot.keypoint is not None else None
        self.action_expert.copy_video_projection(self.mot.video.patch_embedding)
        return {"load": load_report, "interpolation": interp_report}


def _frame_times(t: torch.Tensor, frames: int) -> torch.Tensor:
    """(B,) time -> (B, frames) with the anchor frame 0 at t = 0."""
    out = t[:, None].expand(-1, frames).clone()
    out[:, 0] = 0
    return out


def _randn_like(x: torch.Tensor, generator) -> torch.Tensor:
    return torch.randn(x.shape, generator=generator, dtype=x.dtype, device=x.device)
