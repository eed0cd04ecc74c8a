"""Presets, derived sizes and paper-scale parameter counts on the meta device (config.py)."""

import pytest
import torch

from skelwam_model import SkelWAM, SkelWAMConfig
from skelwam_model.modeling.blocks import param_count
from skelwam_model.presets import load_preset


def test_paper_presets_derived_sizes():
    real, sim = load_preset("paper_real"), load_preset("paper_sim")
    assert real.latent_shape == (48, 4, 24, 24)
    assert real.tokens_per_latent_frame == 144 and real.video_tokens == 576
    assert (real.clip.action_len, real.action.action_dim, real.clip.history) == (73, 42, 3)
    assert (sim.clip.action_len, sim.action.action_dim, sim.clip.history) == (37, 38, 4)
    assert (sim.flow.steps_video, sim.flow.steps_keypoint, sim.flow.steps_action) == (10, 10, 5)
    assert load_preset("tiny").seq_len == 64
    with pytest.raises(ValueError, match="num_frames"):
        load_preset("tiny").with_(clip=load_preset("tiny").clip.__class__(num_frames=12))


def test_paper_parameter_counts_on_meta_device():
    with torch.device("meta"):
        model = SkelWAM(load_preset("paper_real"))
    video, keypoint = param_count(model.mot.video), param_count(model.mot.keypoint)
    assert video == pytest.approx(5.0e9, rel=0.01)           # Wan2.2-TI2V-5B DiT
    assert keypoint == pytest.approx(0.64e9, rel=0.05)
    assert param_count(model.mot.video.blocks[0]) == pytest.approx(163.7e6, rel=0.001)
    assert param_count(model.action_expert) < 0.1e9


def test_tiny_parameter_counts():
    model = SkelWAM(load_preset("tiny"))
    # the Keypoint Expert is 96 wide (>= the 84 values of a hand token, config.HEAD_NORM_DOF), so it
    # outweighs the 64-wide video stream
    assert param_count(model.mot.video) == pytest.approx(174e3, rel=0.02)
    assert param_count(model.mot.keypoint) == pytest.approx(285e3, rel=0.02)


def test_every_preset_file_loads_and_sets_only_config_parts():
    from skelwam_model.presets import PRESETS, load_preset

    assert set(PRESETS) == {"tiny", "tiny128", "small", "paper_real", "paper_sim"}
    configs = {name: load_preset(name) for name in PRESETS}
    assert configs["paper_real"] == SkelWAMConfig()                      # the defaults are the paper's model
    assert configs["tiny128"].video.dim == configs["tiny"].video.dim     # tiny128 builds on tiny ...
    assert configs["tiny128"].clip.image_size == (128, 128)              # ... at 128 px
    assert configs["paper_sim"].flow.steps_video == 10
