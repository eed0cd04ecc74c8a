"""The MoT: group decomposition, causality, stream isolation, tokenisers (skelwam_model/modeling/mot.py)."""

import torch

from skelwam_model import MoTInputs
from skelwam_model.modeling.experts import KP_NOISY_ROLE
from skelwam_model.modeling.mot import MoT
from skelwam_model.presets import load_preset

from .conftest import make_batch, randomise


def _inputs(cfg, dtype=torch.float64, seed=0) -> MoTInputs:
    b = make_batch(cfg, batch=2, dtype=dtype, seed=seed)
    g = torch.Generator().manual_seed(seed + 1)
    t = lambda n: torch.rand(2, n, generator=g, dtype=dtype) * 1000
    return MoTInputs(video_noisy=b["video_latents"], video_noisy_t=t(cfg.clip.latent_frames),
                     video_cond=torch.randn_like(b["video_latents"]), video_cond_t=t(cfg.clip.latent_frames),
                     kp_history=b["keypoint_history"], kp_noisy=b["keypoints"],
                     kp_noisy_t=t(cfg.clip.num_frames), text=b["text"])


def _mot(cfg):
    torch.manual_seed(0)
    mot = MoT(cfg).double().eval()
    randomise(mot)
    return mot


def _replace(inputs: MoTInputs, **changes) -> MoTInputs:
    return MoTInputs(**{**inputs.__dict__, **changes})


def test_two_group_passes_equal_the_joint_pass(cfg):
    mot, inputs = _mot(cfg), _inputs(cfg)
    with torch.no_grad():
        joint, grouped = mot(inputs), mot(inputs, grouped=True)
    assert joint.video.shape == (2, *cfg.latent_shape)
    assert joint.keypoints.shape == (2, 13, 2, 21, 4)
    assert joint.video.abs().mean() > 1e-3           # randomised weights: non-trivial output
    torch.testing.assert_close(joint.video, grouped.video, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(joint.keypoints, grouped.keypoints, rtol=1e-10, atol=1e-10)


def test_future_frames_do_not_change_earlier_outputs(cfg):
    mot, inputs = _mot(cfg), _inputs(cfg)
    future_video = inputs.video_noisy.clone()
    future_video[:, :, 2:] += 1.0                    # latent frames 2, 3
    future_kp = inputs.kp_noisy.clone()
    future_kp[:, 5:] += 1.0                          # keypoint frames 5..12
    with torch.no_grad():
        base = mot(inputs)
        moved = mot(_replace(inputs, video_noisy=future_video, kp_noisy=future_kp))
    torch.testing.assert_close(moved.video[:, :, :2], base.video[:, :, :2], rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(moved.keypoints[:, :5], base.keypoints[:, :5], rtol=1e-10, atol=1e-10)
    assert (moved.video[:, :, 2:] - base.video[:, :, 2:]).abs().max() > 1e-3
    assert (moved.keypoints[:, 5:] - base.keypoints[:, 5:]).abs().max() > 1e-3


def test_streams_only_see_their_allowed_conditions(cfg):
    mot, inputs = _mot(cfg), _inputs(cfg)
    with torch.no_grad():
        base = mot(inputs)
        # v^n sees k^h but never v^c or k^n; k^n sees v^c but never v^n or k^h
        other = mot(_replace(inputs, video_cond=inputs.video_cond + 1, kp_history=inputs.kp_history + 1))
        swapped = mot(_replace(inputs, video_noisy=inputs.video_noisy + 1))
    assert (other.video - base.video).abs().max() > 1e-3            # from k^h
    assert (other.keypoints - base.keypoints).abs().max() > 1e-3    # from v^c
    torch.testing.assert_close(swapped.keypoints, base.keypoints, rtol=1e-10, atol=1e-10)
    only_cond = mot(_replace(inputs, video_cond=inputs.video_cond + 1))
    torch.testing.assert_close(only_cond.video, base.video, rtol=1e-10, atol=1e-10)


def test_hand_level_keypoint_encoder_one_token_per_hand(cfg):
    mot = _mot(cfg)
    kp = torch.randn(1, 13, 2, 21, 4, dtype=torch.float64)
    tokens = mot.keypoint.embed_keypoints(kp, KP_NOISY_ROLE)         # (1, 26, 32)
    assert tokens.shape == (1, 26, cfg.keypoint.dim)
    e = mot.keypoint
    frame, hand = 7, 1
    expected = (e.keypoint_encoder(kp[0, frame, hand].reshape(84)) + e.hand_embedding[hand]
                + e.role_embedding[KP_NOISY_ROLE])
    torch.testing.assert_close(tokens[0, 2 * frame + hand], expected)
    # the head's 84 values per hand map back to (21, 4) in the same order
    assert torch.equal(e.unembed(kp.flatten(-2).flatten(1, 2)), kp)


def test_unpatchify_inverts_wan_patch_order():
    cfg = load_preset("tiny")
    mot = MoT(cfg)
    c, f, h, w = cfg.latent_shape
    x = torch.randn(2, c, f, h, w)
    # Wan head layout: per token (p, q, r, c) with tokens in (f, h, w) order
    tokens = x.reshape(2, c, f, 1, h // 2, 2, w // 2, 2).permute(0, 2, 4, 6, 3, 5, 7, 1).reshape(2, -1, 4 * c)
    assert torch.equal(mot.video.unpatchify(tokens), x)


def test_gradient_checkpointing_gives_the_same_gradients(cfg):
    inputs = _inputs(cfg)
    grads = []
    for ckpt in (False, True):
        mot = _mot(cfg).train()
        mot.gradient_checkpointing = ckpt
        out = mot(inputs)
        (out.video.square().mean() + out.keypoints.square().mean()).backward()
        grads.append(mot.keypoint.blocks[0].self_attn.q.weight.grad.clone())
    torch.testing.assert_close(grads[0], grads[1])


def test_keypoint_layout_matches_skelpipe_flat_vector(cfg):
    """The on-disk 168-vector (hand, joint, channel) splits into the two 84-value hand tokens."""
    from skelpipe.keypoints import FLAT_SIZE, from_flat

    mot = _mot(cfg)
    flat = torch.randn(1, 1, FLAT_SIZE, dtype=torch.float64)               # one frame
    kp = torch.from_numpy(from_flat(flat.numpy()).astype("float64"))      # (1, 1, 2, 21, 4)
    tokens = mot.keypoint.embed_keypoints(kp, KP_NOISY_ROLE)             # (1, 2, D)
    e = mot.keypoint
    for hand in (0, 1):
        hand_values = flat[0, 0, hand * 84:(hand + 1) * 84].float().double()
        expected = e.keypoint_encoder(hand_values) + e.hand_embedding[hand] + e.role_embedding[KP_NOISY_ROLE]
        torch.testing.assert_close(tokens[0, hand], expected, rtol=1e-6, atol=1e-6)
