"""Flow-matching scheduler, Euler step and masked losses (skelwam_model/modeling/flow.py)."""

import pytest
import torch

from skelwam_model.modeling.flow import (
    FlowScheduler,
    add_noise,
    euler_step,
    keypoint_loss_mask,
    masked_mean,
    shift_time,
    video_loss,
)


@pytest.mark.parametrize("shift", [1.0, 5.0])
def test_shift_maps_the_unit_interval_monotonically(shift):
    u = torch.linspace(0, 1, 101, dtype=torch.float64)
    tau = shift_time(u, shift)
    assert tau[0] == 0 and tau[-1] == 1
    assert (tau.diff() > 0).all()


def test_loss_weight_matches_fast_wam_numbers():
    video = FlowScheduler(5.0)
    assert video.weight_norm == pytest.approx(0.18950, abs=1e-4)
    w = video.loss_weight(torch.tensor([0.0, 0.1, 0.5, 1.0], dtype=torch.float64))
    torch.testing.assert_close(w, torch.tensor([0.0, 0.631, 2.076, 0.0], dtype=torch.float64),
                               atol=2e-3, rtol=0)
    uniform = FlowScheduler(1.0)
    assert uniform.weight_norm == pytest.approx(0.24909, abs=1e-4)
    assert float(uniform.loss_weight(torch.tensor(0.5))) == pytest.approx(1.580, abs=2e-3)


@pytest.mark.parametrize("shift", [1.0, 5.0])
def test_loss_weight_has_unit_mean_under_its_own_sampling(shift):
    sched = FlowScheduler(shift)
    tau = sched.sample_tau(200_000, torch.Generator().manual_seed(0))
    assert float(sched.loss_weight(tau).mean()) == pytest.approx(1.0, abs=0.01)


def test_euler_sigmas_and_exactness_for_a_constant_velocity():
    torch.testing.assert_close(FlowScheduler(5.0).sigmas(3),
                               torch.tensor([1.0, 10 / 11, 5 / 7, 0.0], dtype=torch.float64))
    torch.testing.assert_close(FlowScheduler(1.0).sigmas(5),
                               torch.tensor([1.0, 0.8, 0.6, 0.4, 0.2, 0.0], dtype=torch.float64))
    x, noise = torch.randn(3, 5, dtype=torch.float64), torch.randn(3, 5, dtype=torch.float64)
    for shift, steps in ((5.0, 3), (1.0, 7)):
        sigmas = FlowScheduler(shift).sigmas(steps).tolist()
        state = noise.clone()
        for s, s_next in zip(sigmas[:-1], sigmas[1:]):
            state = euler_step(state, noise - x, s, s_next)   # the true velocity of the straight path
        torch.testing.assert_close(state, x)


def test_add_noise_interpolates_data_and_noise():
    x, noise = torch.zeros(2, 3, 4), torch.ones(2, 3, 4)
    out = add_noise(x, noise, torch.tensor([0.0, 0.25]))
    assert torch.all(out[0] == 0) and torch.allclose(out[1], torch.full((3, 4), 0.25))


def test_masked_mean_and_video_loss_ignore_masked_frames():
    values = torch.tensor([[1.0, 3.0, 100.0], [5.0, 5.0, 5.0]])
    mask = torch.tensor([[True, True, False], [False, False, False]])
    torch.testing.assert_close(masked_mean(values, mask), torch.tensor([2.0, 0.0]))
    pred, target = torch.zeros(1, 2, 3, 2, 2), torch.zeros(1, 2, 3, 2, 2)
    pred[:, :, 0] = 10.0                                   # error only on the (masked) anchor
    pred[:, :, 1] = 1.0
    loss = video_loss(pred, target, torch.tensor([[False, True, True]]), torch.tensor([2.0]))
    assert float(loss) == pytest.approx(2.0 * 0.5)         # mean of frames 1 (1.0) and 2 (0.0), times omega


def test_keypoint_mask_uses_gt_validity_for_coords_and_frames_for_m():
    kp = torch.zeros(1, 3, 2, 21, 4)
    kp[..., 3] = -0.5
    kp[0, 1, 0, 5, 3] = 0.5                                # one valid point, frame 1
    frame_valid = torch.tensor([[True, True, False]])
    mask = keypoint_loss_mask(kp, frame_valid)
    assert not mask[0, 0].any()                            # the anchor is never supervised
    assert mask[0, 1, 0, 5].all() and int(mask[0, 1, ..., :3].sum()) == 3
    assert mask[0, 1, ..., 3].all()                        # validity supervised on every point
    assert not mask[0, 2].any()                            # padded frame
