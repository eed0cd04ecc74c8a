"""Accuracy of the two-stage metric lift on exact synthetic detections (known 3-D hands, known K)."""

from __future__ import annotations

import numpy as np
import pytest

from skelpipe.camera import Intrinsics, project_points
from skelpipe.human.lift import HandObservations, LiftSettings, lift_hands
from skelpipe.human.synthetic import make_hand, random_hands
from skelpipe.skeleton import hand_length

# a 1080p camera with the default 69 degree horizontal FOV (f ~ 1397 px)
INTR = Intrinsics.from_fov(1920, 1080, 69.0)
NO_SMOOTHING = LiftSettings(smoothness_m=None)


def errors(points: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative wrist depth error (N,) and 3-D keypoint errors (N, 21), metres."""
    depth = np.abs(points[:, 0, 2] - truth[:, 0, 2]) / truth[:, 0, 2]
    return depth, np.linalg.norm(points - truth, axis=-1)


@pytest.fixture(scope="module")
def hands():
    return random_hands(500, INTR, np.random.default_rng(7))


@pytest.fixture(scope="module")
def lifted(hands):
    obs = HandObservations.single_frames(hands.pixels, hands.joints_rel, hands.hand_size_m)
    return lift_hands(obs, INTR, NO_SMOOTHING)


def test_accuracy_on_exact_synthetic_detections(hands, lifted):
    # the synthetic set spans the ranges
    assert hands.points_cam[:, 0, 2].min() < 0.35 and hands.points_cam[:, 0, 2].max() > 0.85
    assert np.degrees(hands.off_centre).max() > 25.0
    assert lifted.ok.all()
    depth, err3d = errors(lifted.points_cam, hands.points_cam)
    assert np.median(depth) <= 0.005 and np.percentile(depth, 95) <= 0.01
    assert np.median(err3d) <= 0.002 and np.percentile(err3d, 95) <= 0.006
    assert np.median(lifted.rmse_px) <= 1.2


def test_hand_length_is_the_given_size(hands, lifted):
    np.testing.assert_allclose(hand_length(lifted.points_cam), hands.hand_size_m, rtol=1e-9)
    # the estimator's joints came at a 0.9-1.1 scale: the factor undoes it (units: m per unit)
    true_length = hand_length(hands.joints_rel)
    np.testing.assert_allclose(lifted.scale * true_length, hands.hand_size_m, rtol=1e-9)


@pytest.mark.parametrize("crop_bias", [False, True])
def test_stage2_beats_stage1_on_off_centre_rotated_hands(crop_bias):
    hands = random_hands(300, INTR, np.random.default_rng(11), crop_bias=crop_bias)
    obs = HandObservations.single_frames(hands.pixels, hands.joints_rel, hands.hand_size_m)
    res = lift_hands(obs, INTR, NO_SMOOTHING)
    off = hands.off_centre > np.radians(15.0)
    assert off.sum() > 50
    _, err1 = errors(res.stage1_points_cam[off], hands.points_cam[off])
    depth2, err2 = errors(res.points_cam[off], hands.points_cam[off])
    assert np.median(err2) < 0.5 * np.median(err1)
    assert np.percentile(err2, 95) < np.percentile(err1, 95)
    assert np.median(res.rmse_px[off]) < np.median(res.stage1_rmse_px[off])
    # even a 20-30 degree orientation bias of a crop-based estimator is corrected
    assert np.percentile(depth2, 95) <= 0.01


def test_lens_distortion_is_modelled():
    intr = Intrinsics(900.0, 905.0, 640.0, 355.0, 1280, 720, (-0.28, 0.09, 0.001, -0.0005, -0.01))
    hands = random_hands(150, intr, np.random.default_rng(3))
    obs = HandObservations.single_frames(hands.pixels, hands.joints_rel, hands.hand_size_m)
    res = lift_hands(obs, intr, NO_SMOOTHING)
    depth, err3d = errors(res.points_cam, hands.points_cam)
    assert np.median(depth) <= 0.005 and np.median(err3d) <= 0.003
    assert np.median(res.rmse_px) <= 1.2  # measured with the distortion model


def test_temporal_smoothness_reduces_depth_jitter():
    rng = np.random.default_rng(5)
    hand = make_hand(0.18, rng.uniform(0, 0.5, (5, 3)), np.zeros(5))
    frames = 90
    t = np.arange(frames) / 30.0
    wrist = np.stack([0.05 * np.sin(t), 0.03 * np.cos(t), 0.8 + 0.05 * np.sin(0.5 * t)], axis=1)
    truth = hand[None] + wrist[:, None, :]
    pixels = project_points(truth.reshape(-1, 3), INTR)[:, :2].reshape(frames, 21, 2)
    pixels = pixels + rng.normal(0, 2.0, pixels.shape)
    rel = truth - truth[:, :1]
    obs = HandObservations(pixels, np.ones((frames, 21)), rel, np.full(frames, 0.18),
                           np.zeros(frames, dtype=int), np.arange(frames))
    rough = lift_hands(obs, INTR, NO_SMOOTHING)
    smooth = lift_hands(obs, INTR, LiftSettings(smoothness_m=0.002))
    err_rough = np.abs(rough.points_cam[:, 0, 2] - truth[:, 0, 2])
    err_smooth = np.abs(smooth.points_cam[:, 0, 2] - truth[:, 0, 2])
    assert err_smooth.mean() < 0.7 * err_rough.mean()


def test_unusable_hand_frames_are_not_lifted(hands):
    conf = np.ones((3, 21))
    conf[0, 4:] = 0.0  # only 4 confident keypoints
    joints = hands.joints_rel[:3].copy()
    joints[1] = 0.0    # degenerate estimator joints (zero length)
    obs = HandObservations.single_frames(hands.pixels[:3], joints, hands.hand_size_m[:3], conf)
    res = lift_hands(obs, INTR, NO_SMOOTHING)
    assert res.ok.tolist() == [False, False, True]
    assert np.isnan(res.points_cam[:2]).all() and np.isfinite(res.points_cam[2]).all()


def test_empty_batch():
    obs = HandObservations.single_frames(np.zeros((0, 21, 2)), np.zeros((0, 21, 3)), 0.18)
    res = lift_hands(obs, INTR)
    assert res.points_cam.shape == (0, 21, 3) and res.ok.shape == (0,)


def test_missing_keypoints_as_nan_are_ignored(hands):
    pixels = hands.pixels[:50].copy()
    pixels[:, 13:] = np.nan  # ring and little finger not detected
    obs = HandObservations.single_frames(pixels, hands.joints_rel[:50], hands.hand_size_m[:50])
    res = lift_hands(obs, INTR, NO_SMOOTHING)
    assert res.ok.all()
    _, err3d = errors(res.points_cam, hands.points_cam[:50])
    assert np.median(err3d) <= 0.004 and np.isfinite(res.rmse_px).all()


@pytest.mark.parametrize("settings", [NO_SMOOTHING, LiftSettings()])
def test_jacobian_chunking_changes_no_bit(hands, settings, monkeypatch):
    """The solver builds its Jacobians a chunk of hand-frames at a time (memory bounded in clip
    length); every hand-frame's terms are its own, so any chunk size gives the same bits."""
    import skelpipe.human.lift as lift

    n = len(hands.pixels)
    obs = HandObservations(hands.pixels, np.ones((n, 21)), hands.joints_rel, hands.hand_size_m,
                           np.arange(n) // 100, np.arange(n) % 100)          # 5 tracks of 100 frames
    whole = lift_hands(obs, INTR, settings)
    monkeypatch.setattr(lift, "JACOBIAN_CHUNK", 7)
    chunked = lift_hands(obs, INTR, settings)
    for name in ("points_cam", "stage1_points_cam", "rmse_px", "rotation_correction_rad"):
        assert np.array_equal(getattr(whole, name), getattr(chunked, name), equal_nan=True), name
