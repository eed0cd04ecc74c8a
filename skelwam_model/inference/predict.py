"""Predict one frame with a trained run: V -> K -> A, decoded, in the dataset's units.

Inputs are taken from a dataset episode at frame ``t`` exactly as training cut them: frame t
of the run condition's video (overlay or RGB; VAE-encoded: the anchor latent), the keypoints
k_t, the history ``t - s (H-1) .. t`` and the episode's task. Outputs:

- keypoints (T, 2, 21, 4): u, v (fractions of the stored frame), d (metres), valid; at frames
  ``t + s i`` (frame 0 is the observed k_t); None for conditions without keypoint streams;
- actions (L_a, D) in the dataset's action units, one name per dimension, at steps ``t + j``;
- the decoded video (T, h, w, 3) uint8 at the preset's size (overlay or RGB);

beside the ground truth at the same frames. Arrays only: ``skelpipe predict``
(``skelpipe.stages.predict``) writes them to files and to Rerun.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from skelpipe.dataset.reader import DatasetReader
from skelpipe.dataset.schema import OVERLAY_FEATURE
from skelpipe.dataset.stats import ActionNorm, KeypointStats
from skelpipe.errors import BadConfig, BadInput
from skelpipe.keypoints import denormalise, normalise

from ..data.cache import EncoderSpec, build_text_encoder, build_vae, state_dict_digest
from ..data.clips import (
    EpisodeData,
    action_indices,
    build_clip,
    clip_frame_indices,
    columns_at_rate,
    episode_task,
    invalid_keypoints,
)
from ..data.timebase import control_length, iter_resampled, nearest_frames
from ..weights.checkpoints import load_model
from ..weights.vae import TinyVideoVAE, frames_to_tensor, resize_frame, tensor_to_frames
from .config import PredictConfig
from .sampler import Observation, Steps, sample


@dataclass(frozen=True)
class PredictResult:
    """Prediction beside ground truth (see the module docstring for shapes and units);
    keypoints is None for conditions without keypoint streams; video_feature: the video predicted;
    control_hz: the rate the frame indices count in; condition: the run's; action_unit: the
    dataset's action unit string (None where it has none); files: what the stage wrote."""

    keypoints: np.ndarray | None
    keypoint_frames: np.ndarray
    actions: np.ndarray
    action_names: tuple[str, ...]
    action_frames: np.ndarray
    video: np.ndarray
    gt_keypoints: np.ndarray
    gt_keypoint_valid: np.ndarray
    gt_actions: np.ndarray | None
    gt_action_valid: np.ndarray
    gt_video: np.ndarray
    video_feature: str = OVERLAY_FEATURE
    control_hz: float = 0.0
    condition: str = "skeleton"
    action_unit: str | None = None
    files: dict[str, Path] | None = None


def load_vae(run: Path, info: dict):
    """The frozen VAE the run's caches were made with (identity checked)."""
    spec = EncoderSpec.from_json(info["config"]["encoders"])
    channels = info["model"]["video"]["latent_channels"]
    if spec.vae == "tiny":
        vae = TinyVideoVAE(channels)
        vae.load_state_dict(load_file(str(Path(run) / "vae.safetensors")))
        vae = vae.eval().requires_grad_(False)
        vae_id = "tiny:" + state_dict_digest(vae)
    else:
        vae, vae_id = build_vae(spec, channels)
    if vae_id != info["encoders"]["vae"]:
        raise BadInput(run, "the VAE differs from the one this run was trained with")
    return vae


@torch.no_grad()
def predict(cfg: PredictConfig) -> PredictResult:
    """Sample V -> K -> A at one frame, decode and de-normalise (arrays; nothing is written)."""
    model, info = load_model(cfg.run)
    mcfg = model.cfg
    clip_cfg = mcfg.clip
    video_key, with_kp = mcfg.condition.video_feature, mcfg.condition.has_keypoints
    kp_stats = KeypointStats.from_json(info["keypoint_stats"])
    action_norm = ActionNorm.from_json(info["action"])
    reader = DatasetReader(cfg.dataset)
    if not 0 <= cfg.episode < reader.num_episodes:
        raise BadConfig(None, f"episode: {cfg.episode} is out of range; {cfg.dataset} has "
                              f"{reader.num_episodes} episodes (0-based)")
    hz, source_length = clip_cfg.control_hz, int(reader.episodes[cfg.episode]["length"])
    length = control_length(source_length, reader.fps, hz)                  # control steps
    if not 0 <= cfg.frame < length:
        raise BadConfig(None, f"frame: {cfg.frame} is out of range; episode {cfg.episode} has {length} "
                              f"control steps at {hz:g} Hz")
    if video_key not in reader.video_keys:
        hint = "; run `skelpipe render-overlay` first" if video_key == OVERLAY_FEATURE else ""
        raise BadInput(cfg.dataset, f"has no video {video_key!r} (the run's condition {mcfg.condition.value}){hint}")
    has_actions = "action" in reader.info["features"]
    if has_actions:
        names = tuple(reader.info["features"]["action"].get("names") or ())
        if names != action_norm.names:
            raise BadInput(cfg.dataset, "its action names differ from the run's; predictions would be mislabelled")

    raw_kp, raw_actions = columns_at_rate(reader, cfg.episode, hz, has_actions)  # at the control rate
    episode = EpisodeData(normalise(raw_kp, kp_stats),
                          None if raw_actions is None else action_norm.normalise(raw_actions),
                          episode_task(reader, cfg.episode))
    clip = build_clip(episode, cfg.frame, clip_cfg, invalid_keypoints(kp_stats), mcfg.action.action_dim)

    vae = load_vae(cfg.run, info)
    frames_idx = clip_frame_indices(cfg.frame, clip_cfg)
    source = nearest_frames(length, reader.fps, hz, source_length)[frames_idx[frames_idx < length]]
    decoded = reader.iter_video(cfg.episode, video_key, int(source[0]), int(source[-1] - source[0]) + 1)
    gt_video = [resize_frame(f, clip_cfg.image_size) for f in iter_resampled(decoded, source - source[0])]
    anchor = vae.encode(frames_to_tensor(np.stack(gt_video[:1])))            # (1, C, 1, h, w)
    text_enc, _ = build_text_encoder(EncoderSpec.from_json(info["config"]["encoders"]),
                                     mcfg.video.text_dim, mcfg.video.text_len)
    obs = Observation(anchor_latent=anchor, text=text_enc.encode([clip.task]),
                      keypoints=torch.from_numpy(clip.keypoints[:1]) if with_kp else None,
                      history=torch.from_numpy(clip.keypoint_history[None]) if with_kp else None)
    steps = Steps(*cfg.steps) if cfg.steps else None
    pred = sample(model, obs, steps, generator=torch.Generator().manual_seed(cfg.seed))

    video = tensor_to_frames(vae.decode(pred.video_latents))                 # (T, h, w, 3)
    keypoints = None
    if with_kp:
        keypoints = denormalise(pred.keypoints[0].numpy(), kp_stats)         # (T, 2, 21, 4)
        keypoints[0] = raw_kp[cfg.frame]                                     # the observed anchor k_t
    actions = action_norm.denormalise(pred.actions[0].numpy())               # (L_a, D)
    gt_valid = frames_idx < length
    gt_kp = np.zeros((len(frames_idx), *raw_kp.shape[1:]), np.float32)
    gt_kp[gt_valid] = raw_kp[frames_idx[gt_valid]]
    a_idx = action_indices(cfg.frame, clip_cfg)
    a_valid = a_idx < length
    gt_actions = None
    if raw_actions is not None:
        gt_actions = np.zeros_like(actions)
        gt_actions[a_valid] = raw_actions[a_idx[a_valid]]

    return PredictResult(keypoints, frames_idx, actions, action_norm.names, a_idx, video, gt_kp, gt_valid,
                         gt_actions, a_valid, np.stack(gt_video), video_key, hz,
                         info.get("config", {}).get("condition", "skeleton"), info["action"].get("unit"))
