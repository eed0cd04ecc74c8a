"""Training clips from skelpipe datasets (the paper's implementation details).

A clip is anchored at a frame ``t`` of an episode (all indices at the preset's control rate,
``ClipConfig.control_hz``; datasets of another frame rate are resampled to it first, see
:mod:`.timebase`):

- keypoint frames ``t + s i``, ``i = 0 .. T-1`` (13; frame 0 is the anchor k_0),
- keypoint history ``t - s (H-1) .. t`` (H frames, oldest first, ending at the observed k_t:
  the paper's ``K_hist = {k_{t-H_h}, ..., k_t}``),
- the action chunk ``t .. t + s (T-1)`` (73 real / 37 sim steps),
- overlay video frames at the keypoint frame indices (their VAE latents come from the cache).

Indices outside the episode are masked (``*_valid`` False) and filled with *invalid* values
(keypoints all-invalid: u, v, d = 0, m = -0.5; actions 0), never with plausible-looking data.

Sampling is a pure function of (seed, draw number): draw ``k`` picks its domain from the
robot:human ratio pattern and then the ``j``-th clip of that domain's seeded permutation of
epoch ``j // n``. The whole sampler state is therefore the number of draws so far, which is
what checkpoints store (exact resume, any number of loader workers).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from skelpipe.dataset.reader import DatasetReader
from skelpipe.dataset.stats import ActionNorm, KeypointStats
from skelpipe.keypoints import normalise

from ..modeling.config import ClipConfig
from .timebase import control_length, needs_resampling, resample_keypoints, resample_linear, source_positions


class Domain(enum.IntEnum):
    ROBOT = 0
    HUMAN = 1


# ---- pure index arithmetic --------------------------------------------------------------------

def clip_frame_indices(anchor: int, clip: ClipConfig) -> np.ndarray:
    """(T,) int64 frame indices of the clip's keypoint / video frames: anchor + s * i."""
    return anchor + clip.stride * np.arange(clip.num_frames, dtype=np.int64)


def history_indices(anchor: int, clip: ClipConfig) -> np.ndarray:
    """(H,) int64 frame indices of the keypoint history, oldest first, ending at the anchor:
    anchor - s * (H-1 .. 0)."""
    return anchor - clip.stride * np.arange(clip.history - 1, -1, -1, dtype=np.int64)


def action_indices(anchor: int, clip: ClipConfig) -> np.ndarray:
    """(L_a,) int64 control steps of the action chunk: anchor .. anchor + s (T - 1)."""
    return anchor + np.arange(clip.action_len, dtype=np.int64)


def take(values: np.ndarray, indices: np.ndarray, fill: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``values[indices]`` with rows outside ``[0, len)`` replaced by ``fill``.

    values: (N, ...); indices: (K,). Returns ((K, ...) array, (K,) bool valid mask).
    """
    valid = (indices >= 0) & (indices < len(values))
    out = np.empty((len(indices),) + values.shape[1:], dtype=values.dtype)
    out[valid] = values[indices[valid]]
    out[~valid] = fill
    return out, valid


def latent_valid_from_frames(frame_valid: np.ndarray, temporal: int = 4) -> np.ndarray:
    """(T,) frame validity -> (T',) latent validity. Latent 0 is frame 0; latent l covers frames
    ``4l-3 .. 4l`` and counts as valid only when all of them are (a latent never mixes real and
    padded frames in the loss)."""
    frame_valid = np.asarray(frame_valid, dtype=bool)
    lat = [bool(frame_valid[0])]
    for l in range(1, 1 + (len(frame_valid) - 1) // temporal):
        lat.append(bool(frame_valid[temporal * l - temporal + 1: temporal * l + 1].all()))
    return np.array(lat, dtype=bool)


def invalid_keypoints(stats: KeypointStats) -> np.ndarray:
    """(2, 21, 4) float32: the normalised value of an all-invalid frame (0, 0, 0, -0.5)."""
    return normalise(np.zeros((1, 2, 21, 4), np.float32), stats)[0]


def mix_domain(draw: int, ratio: tuple[int, int]) -> Domain:
    """Domain of draw ``draw`` under the robot:human ``ratio`` (pattern R..R H..H repeated)."""
    robot, human = ratio
    if human == 0:
        return Domain.ROBOT
    if robot == 0:
        return Domain.HUMAN
    return Domain.ROBOT if draw % (robot + human) < robot else Domain.HUMAN


def domain_draw_index(draw: int, ratio: tuple[int, int]) -> int:
    """How many draws of the same domain came before draw ``draw``."""
    robot, human = ratio
    period = robot + human
    full, rest = divmod(draw, period)
    if mix_domain(draw, ratio) is Domain.ROBOT:
        return full * robot + rest
    return full * human + (rest - robot if robot else rest)


@lru_cache(maxsize=64)
def _permutation(seed: int, domain: int, epoch: int, n: int) -> np.ndarray:
    return np.random.default_rng([seed, domain, epoch]).permutation(n)


# ---- clip references and the sampler -----------------------------------------------------------

@dataclass(frozen=True)
class ClipRef:
    """One clip: dataset index in its domain's list, episode, anchor frame."""

    domain: Domain
    dataset: int
    episode: int
    anchor: int


@dataclass(frozen=True)
class ClipSampler:
    """Deterministic clip draws mixing robot and human clips at ``ratio``.

    robot, human: the candidate clips of each domain; a domain with ratio 0 may be empty.
    """

    robot: tuple[ClipRef, ...]
    human: tuple[ClipRef, ...]
    ratio: tuple[int, int] = (1, 0)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.ratio[0] and not self.robot:
            raise ValueError("the robot datasets yield no clips")
        if self.ratio[1] and not self.human:
            raise ValueError("the human datasets yield no clips")
        if sum(self.ratio) <= 0:
            raise ValueError("ratio must have a positive part")

    def draw(self, k: int) -> ClipRef:
        """The ``k``-th clip (k = 0, 1, ...)."""
        domain = mix_domain(k, self.ratio)
        refs = self.robot if domain is Domain.ROBOT else self.human
        j = domain_draw_index(k, self.ratio)
        epoch, pos = divmod(j, len(refs))
        return refs[int(_permutation(self.seed, int(domain), epoch, len(refs))[pos])]

    def batch(self, step: int, batch_size: int, rank: int = 0, world: int = 1) -> list[ClipRef]:
        """This rank's part of the global batch of ``step`` (global batch = batch_size * world)."""
        first = (step * world + rank) * batch_size
        return [self.draw(first + i) for i in range(batch_size)]


# ---- episodes in memory (small columns only) ---------------------------------------------------

@dataclass
class EpisodeData:
    """The small per-frame columns of one episode. keypoints: (N, 2, 21, 4) float32 normalised;
    actions: (N, D) float32 normalised or None (human); task: the instruction."""

    keypoints: np.ndarray
    actions: np.ndarray | None
    task: str

    @property
    def length(self) -> int:
        return len(self.keypoints)


def episode_task(reader: DatasetReader, ep: int) -> str:
    tasks = reader.episodes[ep].get("tasks") or [""]
    return str(tasks[0])


def columns_at_rate(reader: DatasetReader, ep: int, control_hz: float | None,
                    with_actions: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """One episode's canonical keypoints (N', 2, 21, 4) and actions (N', D) (or None) at
    ``control_hz``: resampled when the dataset's fps differs (linear, masks kept; :mod:`.timebase`),
    as read otherwise (also for ``control_hz=None``)."""
    kp = reader.keypoints(ep)
    actions = reader.column(ep, "action") if with_actions else None
    if control_hz is not None and needs_resampling(reader.fps, control_hz):
        pos = source_positions(control_length(len(kp), reader.fps, control_hz), reader.fps, control_hz)
        kp = resample_keypoints(kp, pos)
        actions = None if actions is None else resample_linear(np.asarray(actions, np.float64), pos)
    return kp, actions


def episode_at_rate(reader: DatasetReader, ep: int, kp_stats: KeypointStats, action_norm: ActionNorm | None,
                    control_hz: float | None = None) -> EpisodeData:
    """One episode at ``control_hz`` (:func:`columns_at_rate`), normalised."""
    kp, actions = columns_at_rate(reader, ep, control_hz, action_norm is not None)
    return EpisodeData(normalise(kp, kp_stats), None if actions is None else action_norm.normalise(actions),
                       episode_task(reader, ep))


def load_episodes(root: Path, kp_stats: KeypointStats, action_norm: ActionNorm | None,
                  control_hz: float | None = None) -> list[EpisodeData]:
    """Every episode of ``root`` at ``control_hz`` (see :func:`episode_at_rate`)."""
    reader = DatasetReader(root)
    return [episode_at_rate(reader, ep, kp_stats, action_norm, control_hz) for ep in range(reader.num_episodes)]


# ---- building one clip / a batch --------------------------------------------------------------

@dataclass(frozen=True)
class Clip:
    """One clip's arrays (numpy, normalised). Shapes for the tiny / paper_real presets:

    keypoints (T, 2, 21, 4), keypoint_valid (T,), keypoint_history (H, 2, 21, 4), history_valid
    (H,), actions (L_a, D) or None, action_valid (L_a,), task str."""

    keypoints: np.ndarray
    keypoint_valid: np.ndarray
    keypoint_history: np.ndarray
    history_valid: np.ndarray
    actions: np.ndarray | None
    action_valid: np.ndarray
    task: str


def build_clip(ep: EpisodeData, anchor: int, clip: ClipConfig, invalid_kp: np.ndarray,
               action_dim: int | None = None) -> Clip:
    """Cut one clip out of an episode (see the module docstring for indices and masks)."""
    kp, kp_valid = take(ep.keypoints, clip_frame_indices(anchor, clip), invalid_kp)
    hist, hist_valid = take(ep.keypoints, history_indices(anchor, clip), invalid_kp)
    if ep.actions is not None:
        actions, action_valid = take(ep.actions, action_indices(anchor, clip), 0.0)
    else:
        actions = None if action_dim is None else np.zeros((clip.action_len, action_dim), np.float32)
        action_valid = np.zeros(clip.action_len, dtype=bool)
    return Clip(kp, kp_valid, hist, hist_valid, actions, action_valid, ep.task)


def clip_refs(domain: Domain, episodes_per_dataset: Sequence[Sequence[EpisodeData]],
              anchor_stride: int = 1) -> tuple[ClipRef, ...]:
    """Every anchor (every ``anchor_stride``-th frame) of every episode as a ClipRef."""
    refs = []
    for d, episodes in enumerate(episodes_per_dataset):
        for e, ep in enumerate(episodes):
            refs.extend(ClipRef(domain, d, e, a) for a in range(0, ep.length, anchor_stride))
    return tuple(refs)


def collate(clips: Sequence[Clip], latents: Sequence[tuple[np.ndarray, np.ndarray]],
            text: torch.Tensor, with_actions: bool) -> dict[str, torch.Tensor]:
    """Stack clips into the batch dict of :meth:`skelwam_model.SkelWAM.losses`.

    latents: per clip ((C, F', H', W') latents, (F',) latent validity); text: (B, L, D).
    """
    batch = {
        "video_latents": torch.from_numpy(np.stack([z for z, _ in latents]).astype(np.float32)),
        "latent_valid": torch.from_numpy(np.stack([v for _, v in latents])),
        "keypoints": torch.from_numpy(np.stack([c.keypoints for c in clips])),
        "keypoint_valid": torch.from_numpy(np.stack([c.keypoint_valid for c in clips])),
        "keypoint_history": torch.from_numpy(np.stack([c.keypoint_history for c in clips])),
        "history_valid": torch.from_numpy(np.stack([c.history_valid for c in clips])),
        "text": text,
    }
    if with_actions:
        batch["actions"] = torch.from_numpy(np.stack([c.actions for c in clips]))
        batch["action_valid"] = torch.from_numpy(np.stack([c.action_valid for c in clips]))
    return batch


# ---- batches ---------------------------------------------------------------------------------

@dataclass
class DatasetSource:
    """One dataset ready for training: its episodes' small columns and its encoder caches
    (a :class:`skelwam_model.data.cache.DatasetCache`: ``latents(ep, anchor)``, ``text(prompts)``)."""

    episodes: list[EpisodeData]
    cache: object


class BatchSource(torch.utils.data.Dataset):
    """Map-style: item ``step`` is this rank's whole batch of that step (a pure function of step),
    so a DataLoader with any number of workers yields the same batches in the same order."""

    def __init__(self, sampler: ClipSampler, sources: dict[Domain, list[DatasetSource]], clip: ClipConfig,
                 invalid_kp: np.ndarray, batch_size: int, with_actions: bool, action_dim: int | None,
                 rank: int = 0, world: int = 1):
        self.sampler, self.sources, self.clip = sampler, sources, clip
        self.invalid_kp, self.batch_size = invalid_kp, batch_size
        self.with_actions, self.action_dim = with_actions, action_dim
        self.rank, self.world = rank, world

    def __len__(self) -> int:
        return 2 ** 62

    def refs(self, step: int) -> list[ClipRef]:
        return self.sampler.batch(step, self.batch_size, self.rank, self.world)

    def __getitem__(self, step: int) -> dict[str, torch.Tensor]:
        refs = self.refs(step)
        clips, latents, texts = [], [], []
        for ref in refs:
            src = self.sources[ref.domain][ref.dataset]
            clips.append(build_clip(src.episodes[ref.episode], ref.anchor, self.clip, self.invalid_kp,
                                    self.action_dim))
            latents.append(src.cache.latents(ref.episode, ref.anchor))
            texts.append(src.cache.text([clips[-1].task])[0])
        batch = collate(clips, latents, torch.stack(texts), self.with_actions)
        batch["domain"] = torch.tensor([int(r.domain) for r in refs])
        return batch


def batches(source: BatchSource, start_step: int, stop_step: int, workers: int = 0):
    """Iterate the batches of steps ``start_step .. stop_step - 1`` (prefetched by ``workers``)."""
    steps = range(start_step, stop_step)
    if workers <= 0:
        return (source[s] for s in steps)
    loader = torch.utils.data.DataLoader(source, batch_size=None, sampler=steps, num_workers=workers,
                                         persistent_workers=False, prefetch_factor=4,
                                         multiprocessing_context="spawn")
    return iter(loader)
