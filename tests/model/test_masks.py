"""Stream mask and Action-Expert masks (skelwam_model/modeling/masks.py)."""

from dataclasses import replace

import pytest
import torch

from skelwam_model import VideoTimeAnchor
from skelwam_model.modeling.config import ActionExpertConfig
from skelwam_model.modeling.masks import (
    Stream,
    action_keypoint_mask,
    action_self_mask,
    action_video_mask,
    joint_meta,
    stream_mask,
    stream_meta,
)
from skelwam_model.presets import load_preset


def _blocks(cfg):
    """Joint mask and the token slice of every stream."""
    meta = joint_meta(cfg)
    mask = stream_mask(meta, meta)
    sizes = [len(stream_meta(cfg, s)) for s in Stream]
    starts = [sum(sizes[:i]) for i in range(4)]
    return mask, {s: slice(starts[i], starts[i] + sizes[i]) for i, s in enumerate(Stream)}


def test_stream_table_matches_the_paper(cfg):
    mask, sl = _blocks(cfg)
    assert mask.shape == (cfg.seq_len, cfg.seq_len) == (64, 64)
    allowed = {(Stream.VIDEO_NOISY, Stream.VIDEO_NOISY), (Stream.VIDEO_NOISY, Stream.KP_HISTORY),
               (Stream.VIDEO_COND, Stream.VIDEO_COND), (Stream.KP_HISTORY, Stream.KP_HISTORY),
               (Stream.KP_NOISY, Stream.KP_NOISY), (Stream.KP_NOISY, Stream.VIDEO_COND)}
    for q in Stream:
        for k in Stream:
            block = mask[sl[q], sl[k]]
            if (q, k) not in allowed:
                assert not block.any(), (q, k)
            elif q != k:
                assert block.all(), (q, k)          # cross-stream paths are full
    assert mask.diagonal().all()                    # no all-blocked row reaches SDPA


def test_within_stream_attention_is_block_causal_by_frame(cfg):
    mask, sl = _blocks(cfg)
    per_frame = cfg.tokens_per_latent_frame         # 4 tokens per latent frame in tiny
    video = mask[sl[Stream.VIDEO_NOISY], sl[Stream.VIDEO_NOISY]]
    frame_of = torch.arange(cfg.video_tokens) // per_frame
    assert torch.equal(video, frame_of[None, :] <= frame_of[:, None])
    assert video[0, 1] and not video[0, per_frame]  # same frame visible, next frame not
    kp = mask[sl[Stream.KP_NOISY], sl[Stream.KP_NOISY]]
    assert kp[0, 1] and kp[1, 0]                    # both hands of a frame see each other
    assert not kp[1, 2] and kp[2, 1]                # frame 0 cannot see frame 1, frame 1 sees 0


def test_paper_sequence_lengths():
    assert load_preset("paper_real").seq_len == 1184
    assert load_preset("paper_sim").seq_len == 1186


def test_action_masks_real_timing():
    cfg = load_preset("paper_real")
    video = action_video_mask(cfg)                  # (73, 4 * 144)
    assert video.shape == (73, 576)
    latent1 = slice(144, 288)
    assert not video[23, latent1].any() and video[24, latent1].all()
    assert video[:, :144].all()                     # the anchor latent is always visible
    assert video[72].all()
    kp = action_keypoint_mask(cfg)                  # (73, 2 * (3 + 13))
    assert kp.shape == (73, 32)
    history, frame1 = slice(0, 6), slice(8, 10)
    assert kp[:, history].all()
    assert not kp[5, frame1].any() and kp[6, frame1].all()
    self_mask = action_self_mask(73)
    assert self_mask[10, 10] and self_mask[10, 3] and not self_mask[10, 11]


def test_action_video_time_anchor_first_and_sim():
    real = load_preset("paper_real")
    assert real.latent_frame_times == (0, 24, 48, 72)
    first = real.with_(action=ActionExpertConfig(video_time_anchor=VideoTimeAnchor.FIRST))
    assert first.latent_frame_times == (0, 6, 30, 54)
    assert load_preset("paper_sim").latent_frame_times == (0, 12, 24, 36)
    assert load_preset("paper_sim").clip.action_len == 37


def test_history_ends_at_the_current_frame():
    """K_hist = {k_{t-s(H-1)}, ..., k_t} (the paper): times -(H-1)..0, oldest first."""
    cfg = load_preset("paper_real")
    hist = stream_meta(cfg, Stream.KP_HISTORY)
    assert hist.time.tolist() == [-2, -2, -1, -1, 0, 0]
    kp = action_keypoint_mask(cfg)                   # history k_t is visible from step 0 on
    assert kp[0, :6].all() and kp[0, 6:8].all() and not kp[0, 8:].any()
    mask = stream_mask(hist, hist)                   # causal within k^h: k_t sees all history
    assert mask[-1].all() and not mask[0, 2:].any()


def test_keypoint_lookahead_lets_a_step_see_the_next_frames():
    """n = action.keypoint_lookahead: step j sees frame i iff s*(i - n) <= j. The paper presets keep
    the paper's mask (n = 0); tiny128 (the transfer benchmark's) sees 2 frames ahead."""
    assert load_preset("paper_real").action.keypoint_lookahead == 0
    assert load_preset("paper_sim").action.keypoint_lookahead == 0
    cfg = load_preset("tiny128")
    assert cfg.action.keypoint_lookahead == 2
    s, hist = cfg.clip.stride, 2 * cfg.clip.history
    kp = action_keypoint_mask(cfg)                   # (73, 2 * (3 + 13))
    for j in range(cfg.clip.action_len):
        last = min(j // s + 2, cfg.clip.num_frames - 1)      # the last prediction frame step j sees
        assert kp[j, :hist].all()
        assert kp[j, hist:hist + 2 * (last + 1)].all() and not kp[j, hist + 2 * (last + 1):].any()
    paper = action_keypoint_mask(cfg.with_(action=replace(cfg.action, keypoint_lookahead=0)))
    assert not paper[5, hist + 2:].any() and paper[6, hist + 2:hist + 4].all()


def test_keypoint_lookahead_out_of_range_is_refused():
    cfg = load_preset("tiny")
    for bad in (-1, cfg.clip.num_frames):
        with pytest.raises(ValueError, match="keypoint_lookahead"):
            cfg.with_(action=replace(cfg.action, keypoint_lookahead=bad))
