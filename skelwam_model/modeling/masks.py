"""Boolean attention masks (True = may attend) for the MoT streams and the Action Expert.

MoT: every token carries a stream id and a time index ``tt`` (latent frame for video, keypoint
frame for hand tokens: history ``-(H-1)..0`` (it ends at the observed ``k_t``, as the paper's
``K_hist = {k_{t-H_h}, ..., k_t}``), prediction ``0..T-1``). With ``ALLOW`` the stream table

    rows = query     VN  VC  KH  KN
              VN      C   .   F   .
              VC      .   C   .   .        C = block-causal in time within the stream
              KH      .   .   C   .        F = full access, . = blocked
              KN      .   F   .   C

``M[a, b] = ALLOW[s_a, s_b] and (s_a != s_b or tt_b <= tt_a)``. Worked example with one token
per frame, v^n and k^n of two frames each (order VN0 VN1 KN0 KN1)::

    VN0  1 0 0 0
    VN1  1 1 0 0
    KN0  0 0 1 0
    KN1  0 0 1 1

The table splits into two independent groups, G1 = {v^n, k^h} and G2 = {v^c, k^n}.

Without keypoint streams (conditions ``overlay`` and ``rgb``: the paper's "w/o keypoints" and
"w/o both") only v^n remains, block-causal in time: k^h and k^n are gone, and v^c, whose only
reader is k^n, goes with them (:func:`mot_streams`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import torch

from skelpipe.skeleton import NUM_HANDS

from .config import SkelWAMConfig


class Stream(enum.IntEnum):
    """The four MoT token streams, in joint-sequence order."""

    VIDEO_NOISY = 0      # v^n
    VIDEO_COND = 1       # v^c
    KP_HISTORY = 2       # k^h
    KP_NOISY = 3         # k^n


CAUSAL, FULL, BLOCKED = 2, 1, 0
STREAM_TABLE = torch.tensor([
    [CAUSAL, BLOCKED, FULL, BLOCKED],      # v^n -> {v^n, k^h}
    [BLOCKED, CAUSAL, BLOCKED, BLOCKED],   # v^c -> v^c
    [BLOCKED, BLOCKED, CAUSAL, BLOCKED],   # k^h -> k^h
    [BLOCKED, FULL, BLOCKED, CAUSAL],      # k^n -> {k^n, v^c}
])
GROUP_1 = (Stream.VIDEO_NOISY, Stream.KP_HISTORY)
GROUP_2 = (Stream.VIDEO_COND, Stream.KP_NOISY)


@dataclass(frozen=True)
class TokenMeta:
    """Per-token stream id and time index of one token sequence. Both (N,) int64."""

    stream: torch.Tensor
    time: torch.Tensor

    def __len__(self) -> int:
        return int(self.stream.numel())

    @staticmethod
    def cat(parts: list[TokenMeta]) -> TokenMeta:
        return TokenMeta(torch.cat([p.stream for p in parts]), torch.cat([p.time for p in parts]))


def mot_streams(cfg: SkelWAMConfig) -> tuple[Stream, ...]:
    """The MoT streams of the config's condition, in joint-sequence order."""
    return tuple(Stream) if cfg.condition.has_keypoints else (Stream.VIDEO_NOISY,)


def history_frames(cfg: SkelWAMConfig) -> torch.Tensor:
    """(H,) int64 clip-frame index of each history frame, oldest first: -(H-1) .. 0."""
    return torch.arange(-cfg.clip.history + 1, 1)


def keypoint_frames(cfg: SkelWAMConfig) -> torch.Tensor:
    """(H + T,) int64 clip-frame index of [history; prediction] frames (0 appears twice: k_t)."""
    return torch.cat([history_frames(cfg), torch.arange(cfg.clip.num_frames)])


def stream_meta(cfg: SkelWAMConfig, stream: Stream) -> TokenMeta:
    """Stream id and time index of every token of one stream, in token order."""
    if stream in (Stream.VIDEO_NOISY, Stream.VIDEO_COND):
        time = torch.arange(cfg.clip.latent_frames).repeat_interleave(cfg.tokens_per_latent_frame)
    elif stream is Stream.KP_HISTORY:
        time = history_frames(cfg).repeat_interleave(NUM_HANDS)
    else:
        time = torch.arange(cfg.clip.num_frames).repeat_interleave(NUM_HANDS)
    return TokenMeta(torch.full_like(time, int(stream)), time)


def joint_meta(cfg: SkelWAMConfig, streams: tuple[Stream, ...] | None = None) -> TokenMeta:
    """Token metadata of the expert-contiguous sequence of ``streams`` (default: the condition's)."""
    return TokenMeta.cat([stream_meta(cfg, s) for s in (streams or mot_streams(cfg))])


def stream_mask(query: TokenMeta, key: TokenMeta) -> torch.Tensor:
    """(Nq, Nk) bool: which key tokens each query token may attend to."""
    table = STREAM_TABLE.to(query.stream.device)
    rule = table[query.stream[:, None], key.stream[None, :]]                # (Nq, Nk)
    same = query.stream[:, None] == key.stream[None, :]
    causal = key.time[None, :] <= query.time[:, None]
    return (rule == FULL) | ((rule == CAUSAL) & same & causal)


# ---- Action Expert ------------------------------------------------------------------------

def action_self_mask(action_len: int) -> torch.Tensor:
    """(L, L) bool: step j sees steps j' <= j."""
    steps = torch.arange(action_len)
    return steps[None, :] <= steps[:, None]


def action_keypoint_mask(cfg: SkelWAMConfig) -> torch.Tensor:
    """(L, 2(H+T)) bool: step j sees keypoint frame i (history i <= 0 included) iff
    s*(i - n) <= j, n = ``action.keypoint_lookahead`` (0: the paper's "at or before its timestep").

    Key order is [history frames -(H-1)..0, prediction frames 0..T-1], two hands each.
    """
    frames = keypoint_frames(cfg).repeat_interleave(NUM_HANDS) - cfg.action.keypoint_lookahead
    steps = torch.arange(cfg.clip.action_len)
    return cfg.clip.stride * frames[None, :] <= steps[:, None]


def action_video_mask(cfg: SkelWAMConfig) -> torch.Tensor:
    """(L, F' * tokens_per_frame) bool: step j sees latent l iff its time stamp tau_v(l) <= j."""
    stamps = torch.tensor(cfg.latent_frame_times).repeat_interleave(cfg.tokens_per_latent_frame)
    steps = torch.arange(cfg.clip.action_len)
    return stamps[None, :] <= steps[:, None]
