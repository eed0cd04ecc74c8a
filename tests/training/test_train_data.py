"""Clip cutting, masks, the deterministic mixed sampler, streamed clip windows and the latent /
text caches (skelwam_model/data/clips.py, skelwam_model/data/cache.py)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import torch

from skelpipe.dataset import OVERLAY_FEATURE, DatasetReader
from skelpipe.dataset.stats import ActionNorm, KeypointStats
from skelpipe.keypoints import normalise
from skelwam_model.data.cache import (
    DatasetCache,
    EncoderSpec,
    build_text_encoder,
    build_vae,
    cache_dir_for,
    iter_clip_windows,
    resize_frame,
)
from skelwam_model.data.clips import (
    BatchSource,
    ClipRef,
    ClipSampler,
    DatasetSource,
    Domain,
    EpisodeData,
    build_clip,
    clip_refs,
    invalid_keypoints,
    latent_valid_from_frames,
    load_episodes,
)
from skelwam_model.modeling.config import ClipConfig
from skelwam_model.presets import load_preset
from skelwam_model.weights.vae import frames_to_tensor

CLIP = ClipConfig()          # 13 frames, history 3, stride 6, 73 actions
STATS = KeypointStats((0.5, 0.5, 0.8), (0.2, 0.2, 0.1), 1)


def _episode(length: int, action_dim: int = 5) -> EpisodeData:
    """Frame i carries the value i everywhere (so a row's origin is readable)."""
    kp = np.repeat(np.arange(length, dtype=np.float32)[:, None, None, None], 2 * 21 * 4).reshape(length, 2, 21, 4)
    kp[..., 3] = 0.5
    actions = np.repeat(np.arange(length, dtype=np.float32)[:, None], action_dim, axis=1)
    return EpisodeData(kp, actions, "stack cups")


def test_history_ends_at_the_anchor_and_is_masked_before_the_episode():
    ep, inv = _episode(100), invalid_keypoints(STATS)
    c = build_clip(ep, 0, CLIP, inv)
    assert c.keypoints.shape == (13, 2, 21, 4) and c.keypoint_history.shape == (3, 2, 21, 4)
    assert c.actions.shape == (73, 5)
    assert c.history_valid.tolist() == [False, False, True]                  # t - 12, t - 6 < 0; k_t
    assert np.array_equal(c.keypoint_history[:2], np.broadcast_to(inv, (2, 2, 21, 4)))
    assert np.array_equal(c.keypoint_history[2], c.keypoints[0])             # the history ends at k_t
    assert np.array_equal(inv[..., 3], np.full((2, 21), -0.5)) and not inv[..., :3].any()
    assert np.array_equal(c.keypoints[:, 0, 0, 0], 6 * np.arange(13))        # frames t + 6 i
    c = build_clip(ep, 7, CLIP, inv)
    assert c.history_valid.tolist() == [False, True, True]
    assert c.keypoint_history[1:, 0, 0, 0].tolist() == [1, 7]                 # t - 6, t (oldest first)


def test_clip_at_the_episode_end_is_masked_not_padded():
    ep, inv = _episode(40), invalid_keypoints(STATS)
    c = build_clip(ep, 30, CLIP, inv)
    assert c.keypoint_valid.tolist() == [True, True] + [False] * 11          # frames 30, 36 only
    assert np.array_equal(c.keypoints[2:], np.broadcast_to(inv, (11, 2, 21, 4)))
    assert c.action_valid.sum() == 10 and c.action_valid[:10].all()           # steps 30..39
    assert np.array_equal(c.actions[:10, 0], np.arange(30, 40)) and not c.actions[10:].any()
    human = build_clip(EpisodeData(ep.keypoints, None, "wave"), 30, CLIP, inv, action_dim=5)
    assert human.actions.shape == (73, 5) and not human.action_valid.any()


def test_latent_validity_needs_all_four_frames():
    frames = np.array([True] * 6 + [False] * 7)                             # frames 0..5 valid
    assert latent_valid_from_frames(frames).tolist() == [True, True, False, False]
    assert latent_valid_from_frames(np.ones(13, bool)).tolist() == [True] * 4
    assert latent_valid_from_frames(np.array([True] + [False] * 12)).tolist() == [True, False, False, False]


def _refs(domain: Domain, n: int) -> tuple[ClipRef, ...]:
    return tuple(ClipRef(domain, 0, 0, a) for a in range(n))


def test_sampler_mixes_at_the_ratio_and_is_a_pure_function_of_the_draw():
    s = ClipSampler(_refs(Domain.ROBOT, 7), _refs(Domain.HUMAN, 5), ratio=(2, 1), seed=3)
    draws = [s.draw(k) for k in range(300)]
    counts = Counter(d.domain for d in draws)
    assert counts[Domain.ROBOT] == 200 and counts[Domain.HUMAN] == 100
    # every epoch of a domain visits each of its clips exactly once
    robot = [d.anchor for d in draws if d.domain is Domain.ROBOT]
    assert all(sorted(robot[i:i + 7]) == list(range(7)) for i in range(0, 196, 7))
    # a fresh sampler (e.g. after a resume) draws the same clips; ranks split the global batch
    again = ClipSampler(_refs(Domain.ROBOT, 7), _refs(Domain.HUMAN, 5), ratio=(2, 1), seed=3)
    assert [again.draw(k) for k in range(300)] == draws
    global_batch = [r for rank in range(2) for r in s.batch(5, 3, rank, 2)]
    assert global_batch == draws[30:36]
    other = ClipSampler(_refs(Domain.ROBOT, 7), _refs(Domain.HUMAN, 5), ratio=(2, 1), seed=4)
    assert [other.draw(k) for k in range(30)] != draws[:30]


def test_sampler_refuses_an_empty_domain():
    with pytest.raises(ValueError, match="human"):
        ClipSampler(_refs(Domain.ROBOT, 3), (), ratio=(2, 1))


def test_clip_windows_stream_every_anchor_with_masked_tails():
    clip = ClipConfig(num_frames=5, stride=2, history=1)
    length = 17
    frames = (np.full((4, 4, 3), i, np.uint8) for i in range(length))
    windows = list(iter_clip_windows(frames, length, clip))
    assert [a for a, _, _ in windows] == list(range(length))
    for anchor, w, valid in windows:
        idx = anchor + 2 * np.arange(5)
        assert valid.tolist() == (idx < length).tolist()
        assert np.array_equal(w[valid, 0, 0, 0], idx[valid])
        assert not w[~valid].any()                                          # black, and masked
    frames = (np.full((4, 4, 3), i, np.uint8) for i in range(length))
    assert [a for a, _, _ in iter_clip_windows(frames, length, clip, anchor_stride=3)] == [0, 3, 6, 9, 12, 15]


def test_latent_cache_equals_direct_vae_encoding_and_is_content_keyed(datasets, tmp_path):
    cfg = load_preset("tiny")
    spec = EncoderSpec()
    vae, vae_id = build_vae(spec, cfg.video.latent_channels)
    text, text_id = build_text_encoder(spec, cfg.video.text_dim, cfg.video.text_len)
    root = datasets["robot"]
    cache = DatasetCache(root, cfg.clip, vae_id, text_id, cache_dir=tmp_path / "c")
    report = cache.encode(vae, text)
    reader = DatasetReader(root)
    length = int(reader.episodes[0]["length"])
    assert report.encoded == 1 and report.prompts == 1
    # anchor 20: decode the overlay frames 20, 26, ..., 92 independently (92 is past the end)
    frames = list(reader.iter_video(0, OVERLAY_FEATURE))
    idx = 20 + 6 * np.arange(13)
    clip = np.stack([resize_frame(frames[i], (64, 64)) if i < length else np.zeros((64, 64, 3), np.uint8)
                     for i in idx])
    expected = vae.encode(frames_to_tensor(clip))[0].numpy()
    got, valid = cache.latents(0, 20)
    assert got.shape == (4, 4, 4, 4)
    assert np.allclose(got, expected, atol=1e-6)
    assert valid.tolist() == latent_valid_from_frames(idx < length).tolist() == [True, True, True, False]
    assert torch.equal(cache.text(["stack cups"])[0], text.encode(["stack cups"])[0])
    # a second run finds everything; another VAE (other weights) is another key
    assert cache.encode(vae, text).encoded == 0
    _, other_id = build_vae(EncoderSpec(vae_seed=1), cfg.video.latent_channels)
    assert DatasetCache(root, cfg.clip, other_id, text_id, cache_dir=tmp_path / "c").missing()[0] == [0]
    assert cache_dir_for(root) == root / ".skelpipe" / "cache"


def test_batches_from_a_stage_made_dataset(datasets, tmp_path):
    cfg = load_preset("tiny")
    spec = EncoderSpec()
    vae, vae_id = build_vae(spec, 4)
    text, text_id = build_text_encoder(spec, 32, 8)
    root = datasets["robot"]
    cache = DatasetCache(root, cfg.clip, vae_id, text_id, cache_dir=tmp_path / "c")
    cache.encode(vae, text)
    reader = DatasetReader(root)
    stats = KeypointStats.from_points(reader.keypoints(0)[..., :3].reshape(-1, 3))
    norm = ActionNorm.from_datasets([root])
    assert norm.names == tuple(reader.info["features"]["action"]["names"]) and len(norm.names) == 42
    episodes = load_episodes(root, stats, norm)
    refs = clip_refs(Domain.ROBOT, [episodes])
    assert len(refs) == reader.episodes[0]["length"]
    source = BatchSource(ClipSampler(refs, (), (1, 0), seed=0), {Domain.ROBOT: [DatasetSource(episodes, cache)]},
                         cfg.clip, invalid_keypoints(stats), batch_size=3, with_actions=True, action_dim=42)
    batch = source[4]
    assert batch["video_latents"].shape == (3, 4, 4, 4, 4)
    assert batch["keypoints"].shape == (3, 13, 2, 21, 4) and batch["keypoint_history"].shape == (3, 3, 2, 21, 4)
    assert batch["actions"].shape == (3, 73, 42) and batch["text"].shape == (3, 8, 32)
    kp, actions = normalise(reader.keypoints(0), stats), norm.normalise(reader.column(0, "action"))
    for i, ref in enumerate(source.refs(4)):
        idx = ref.anchor + 6 * np.arange(13)
        ok = idx < len(kp)
        assert np.array_equal(batch["keypoint_valid"][i].numpy(), ok)
        assert np.array_equal(batch["keypoints"][i].numpy()[ok], kp[idx[ok]])
        steps = ref.anchor + np.arange(73)
        good = steps < len(kp)
        assert np.allclose(batch["actions"][i].numpy()[good], actions[steps[good]])
        # normalised actions de-normalise to the dataset's values (metres, radians)
        assert np.allclose(norm.denormalise(batch["actions"][i].numpy()[good]),
                           reader.column(0, "action")[steps[good]], atol=1e-5)
