"""Loading Wan2.2 DiT safetensors into the Video Expert (skelwam_model/weights/wan_io.py)."""

import json

import pytest
import torch
from safetensors.torch import save_file

from skelpipe.errors import BadInput
from skelwam_model.modeling.experts import VideoExpert
from skelwam_model.presets import load_preset
from skelwam_model.weights.wan_io import diffusers_to_wan_key, load_wan_checkpoint, wan_to_diffusers_key


def _checkpoint_sd(cfg, seed=1):
    torch.manual_seed(seed)
    sd = {k: v.to(torch.bfloat16) for k, v in VideoExpert(cfg).state_dict().items()
          if k != "role_embedding"}                         # the official file has no role embedding
    return sd


def test_official_naming_loads_one_to_one(tmp_path, cfg):
    sd = _checkpoint_sd(cfg)
    sd["img_emb.proj.0.weight"] = torch.zeros(3)            # an I2V-only tensor the 5B model lacks
    save_file(sd, str(tmp_path / "diffusion_pytorch_model.safetensors"))
    expert = VideoExpert(cfg)
    report = load_wan_checkpoint(expert, tmp_path)
    assert report.naming == "wan"
    assert report.missing == ["role_embedding"] and report.new == ["role_embedding"]
    assert report.unexpected == ["img_emb.proj.0.weight"]
    state = expert.state_dict()
    for key, value in sd.items():
        if key in state:
            assert torch.equal(state[key], value.float()), key
    assert "1 missing" in report.summary()


def test_sharded_diffusers_naming_converts(tmp_path, cfg):
    sd = {wan_to_diffusers_key(k): v for k, v in _checkpoint_sd(cfg, seed=2).items()}
    assert "condition_embedder.time_proj.weight" in sd and "blocks.0.attn1.to_out.0.weight" in sd
    assert "blocks.1.norm2.weight" in sd and "scale_shift_table" in sd and "proj_out.bias" in sd
    keys = sorted(sd)
    shards = {"diffusion_pytorch_model-00001-of-00002.safetensors": keys[: len(keys) // 2],
              "diffusion_pytorch_model-00002-of-00002.safetensors": keys[len(keys) // 2:]}
    for name, part in shards.items():
        save_file({k: sd[k] for k in part}, str(tmp_path / name))
    index = {"weight_map": {k: name for name, part in shards.items() for k in part}}
    (tmp_path / "diffusion_pytorch_model.safetensors.index.json").write_text(json.dumps(index))
    expert = VideoExpert(cfg)
    report = load_wan_checkpoint(expert, tmp_path)
    assert report.naming == "diffusers" and not report.unexpected and len(report.files) == 2
    assert torch.equal(expert.blocks[1].norm3.weight, sd["blocks.1.norm2.weight"].float())
    assert torch.equal(expert.head.modulation, sd["scale_shift_table"].float())


def test_key_converter_round_trips_every_key(cfg):
    for key in VideoExpert(cfg).state_dict():
        assert diffusers_to_wan_key(wan_to_diffusers_key(key)) == key


def test_bad_checkpoints_raise_bad_input(tmp_path, cfg):
    with pytest.raises(BadInput, match="does not exist"):
        load_wan_checkpoint(VideoExpert(cfg), tmp_path / "absent")
    with pytest.raises(BadInput, match="no diffusion_pytorch_model"):
        load_wan_checkpoint(VideoExpert(cfg), tmp_path)
    small = load_preset("tiny")
    sd = _checkpoint_sd(small)
    sd["blocks.0.ffn.0.weight"] = torch.zeros(7, 7)
    save_file(sd, str(tmp_path / "diffusion_pytorch_model.safetensors"))
    with pytest.raises(BadInput, match="blocks.0.ffn.0.weight"):
        load_wan_checkpoint(VideoExpert(small), tmp_path)
    (tmp_path / "diffusion_pytorch_model.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(BadInput, match="safetensors"):
        load_wan_checkpoint(VideoExpert(small), tmp_path)


def test_model_load_wan_fills_all_three_experts(tmp_path, cfg):
    from skelwam_model import SkelWAM

    sd = _checkpoint_sd(cfg, seed=3)
    save_file(sd, str(tmp_path / "diffusion_pytorch_model.safetensors"))
    model = SkelWAM(cfg)
    reports = model.load_wan(tmp_path)
    assert reports["load"].new == ["role_embedding"] and not reports["load"].unexpected
    loaded = sd["patch_embedding.weight"].float()
    assert torch.equal(model.mot.video.patch_embedding.weight, loaded)
    assert torch.equal(model.action_expert.video_patch_embedding.weight, loaded)   # frozen copy refreshed
    q = model.mot.keypoint.blocks[0].self_attn.q.weight                            # (64, 96) from (64, 64)
    assert "blocks.0.self_attn.q.weight" in reports["interpolation"].resampled
    torch.testing.assert_close(q[:, 0], sd["blocks.0.self_attn.q.weight"].float()[:, 0] * (64 / 96) ** 0.5)
