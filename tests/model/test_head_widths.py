"""Every stream's velocity head can represent any velocity (skelwam_model/modeling/config.py head_widths).

A velocity head is ``Linear(LayerNorm(x) * (1 + scale) + shift)``. The non-affine LayerNorm takes
two degrees of freedom from its input (the mean and the scale), so at one flow time the head
reaches at most ``width - 2`` output directions: in the others the sampler's initial noise would
pass through every Euler step untouched. The rank is structural, so it is measured on randomly
initialised heads (the zero-initialised output layers of a fresh model have rank 0 by design)."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from skelwam_model import SkelWAM
from skelwam_model.modeling.blocks import Head
from skelwam_model.modeling.config import HEAD_NORM_DOF, KEYPOINT_VALUES_PER_HAND
from skelwam_model.presets import PRESETS, load_preset


def velocity_rank(head: Head, seed: int = 0) -> int:
    """Rank of d(velocity)/d(hidden) of one token at one flow time, with random head weights
    (directions whose gain is under 1e-4 of the largest count as unreachable: the LayerNorm's eps
    leaves the radial direction a gain of about 1e-6)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        head.head.weight.copy_(torch.randn(head.head.weight.shape, generator=g))
    head = head.double()
    width = head.head.in_features
    # a small time embedding keeps (1 + scale) near 1: a unit one puts some (1 + scale) near 0 by
    # chance, which removes a direction at that flow time only, not structurally
    t_emb = 0.1 * torch.randn(1, 1, width, generator=g, dtype=torch.float64)
    x = torch.randn(1, 1, width, generator=g, dtype=torch.float64)
    jac = torch.autograd.functional.jacobian(lambda h: head(h, t_emb).flatten(), x).reshape(-1, width)
    return int(torch.linalg.matrix_rank(jac, rtol=1e-4))


@pytest.mark.parametrize("preset", PRESETS)
def test_every_velocity_head_has_full_rank_over_its_outputs(preset):
    cfg = load_preset(preset)
    streams = cfg.head_widths()
    assert [s for s, _, _ in streams] == ["video.dim", "keypoint.dim", "action.dim"]
    for stream, width, values in streams:
        assert velocity_rank(Head(width, values)) == values, stream


@pytest.mark.parametrize("preset", ("tiny", "tiny128", "small"))
def test_the_models_heads_are_the_checked_widths(preset):
    cfg = load_preset(preset)
    model = SkelWAM(cfg)
    heads = {"video.dim": model.mot.video.head, "keypoint.dim": model.mot.keypoint.head,
             "action.dim": model.action_expert.head}
    for stream, width, values in cfg.head_widths():
        assert (heads[stream].head.in_features, heads[stream].head.out_features) == (width, values)


def test_a_narrow_head_loses_exactly_the_missing_directions():
    # the tiny preset's old 32-wide hand token: 84 values, only 30 reachable directions
    assert velocity_rank(Head(32, KEYPOINT_VALUES_PER_HAND)) == 32 - HEAD_NORM_DOF
    assert velocity_rank(Head(KEYPOINT_VALUES_PER_HAND + HEAD_NORM_DOF, KEYPOINT_VALUES_PER_HAND)) == 84


@pytest.mark.parametrize("part,field,width", [("keypoint", "dim", 32), ("keypoint", "dim", 85),
                                              ("action", "dim", 42), ("video", "dim", 16)])
def test_a_config_narrower_than_its_outputs_is_refused_in_one_line(part, field, width):
    cfg = load_preset("tiny")
    sub = getattr(cfg, part)
    changes = {field: width}
    if part == "action":
        changes["num_heads"] = 2
    if part == "video":
        changes.update(num_heads=1, head_dim=16)
    with pytest.raises(ValueError, match=rf"{part}.dim is {width} wide") as err:
        cfg.with_(**{part: replace(sub, **changes)})
    assert "\n" not in str(err.value)


def test_a_stream_that_does_not_exist_is_not_checked():
    cfg = load_preset("tiny").with_(condition="overlay")
    assert [s for s, _, _ in cfg.head_widths()] == ["video.dim", "action.dim"]
    cfg.with_(keypoint=replace(cfg.keypoint, dim=32))   # no keypoint streams: nothing to refuse
