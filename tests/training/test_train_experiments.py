"""Experiment settings of `skelpipe train`: conditions (ablations), --init, --stats / --action-stats."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file
from train_configs import joint_config

from skelpipe.dataset.stats import KeypointStats
from skelpipe.errors import BadConfig, BadInput
from skelpipe.stages.predict import PredictConfig
from skelpipe.stages.predict import run_predict as predict
from skelwam_model.modeling.config import Condition
from skelwam_model.modeling.experts import VideoExpert
from skelwam_model.training.train import build_model_config, stats_sha256, train
from skelwam_model.weights.checkpoints import load_model, run_condition
from skelwam_model.weights.wan_io import wan_to_diffusers_key

FEW = dict(steps=3, batch_size=2, checkpoint_every=3)


@pytest.mark.parametrize("condition", ["keypoints", "rgb"])
def test_condition_is_stored_and_honoured_by_cache_model_and_predict(condition, datasets, tmp_path):
    out = tmp_path / condition
    result = train(joint_config(datasets["robot"], out, condition=condition, **FEW))
    info = json.loads((out / "run.json").read_text())
    assert info["config"]["condition"] == info["model"]["condition"] == condition
    assert run_condition(info) is Condition(condition)
    rows = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines()]
    train_rows = [r for r in rows if r["kind"] == "train"]
    assert len(train_rows) == 3 and all(r["action"] > 0 for r in train_rows)
    has_kp = Condition(condition).has_keypoints
    assert all((r["keypoint"] > 0) == has_kp for r in train_rows)
    model, _ = load_model(result.run)
    assert (model.mot.keypoint is not None) == has_kp
    # the cache holds latents of the raw RGB video (the condition's video)
    from skelwam_model.data.cache import DatasetCache
    ids = (info["encoders"]["vae"], info["encoders"]["text"])
    assert DatasetCache(datasets["robot"], model.cfg.clip, *ids, video_key="observation.images.rgb").missing() == ([], [])
    pred = predict(PredictConfig(out, datasets["robot"], 0, 3, tmp_path / f"{condition}.rrd", quiet=True))
    assert pred.video_feature == "observation.images.rgb"
    assert pred.files["video"].name.endswith("_rgb.mp4")
    assert (pred.keypoints is not None) == has_kp
    assert pred.actions.shape == (73, 42)
    summary = json.loads(pred.files["json"].read_text())
    assert summary["condition"] == condition and (summary["keypoints"] is None) == (not has_kp)


def test_cache_key_follows_the_condition_video(datasets):
    from skelwam_model.data.cache import DatasetCache
    cfg = build_model_config("tiny", 42)
    overlay = DatasetCache(datasets["robot"], cfg.clip, "tiny:x", "hash", video_key="observation.images.overlay")
    rgb = DatasetCache(datasets["robot"], cfg.clip, "tiny:x", "hash", video_key="observation.images.rgb")
    assert overlay.latent_path(0) != rgb.latent_path(0)


def test_stats_file_fixes_the_normalisation_and_the_run_records_hashes(datasets, joint_run, tmp_path):
    from skelpipe.stages.dataset_tools import StatsConfig, compute_stats
    stats_file, action_file = tmp_path / "stats.json", tmp_path / "action_stats.json"
    shared = compute_stats(StatsConfig((datasets["robot"], datasets["human"]), stats_file, action_file))
    # `skelpipe stats --action-out` pools the robot datasets' actions exactly as a run computes them
    run_actions = json.loads((joint_run.run / "action_stats.json").read_text())
    written = json.loads(action_file.read_text())
    assert written["datasets"] == [str(datasets["robot"])]
    assert written["names"] == run_actions["names"]
    np.testing.assert_allclose(written["mean"], run_actions["mean"], rtol=1e-12)
    np.testing.assert_allclose(written["std"], run_actions["std"], rtol=1e-12)
    out = tmp_path / "fixed"
    train(joint_config(datasets["robot"], out, stats=stats_file, action_stats=action_file, **FEW))
    info = json.loads((out / "run.json").read_text())
    assert KeypointStats.from_json(info["keypoint_stats"]) == shared
    assert info["stats"]["keypoint"] == {"source": str(stats_file.resolve()), "sha256": stats_sha256(shared.to_json())}
    base = json.loads((joint_run.run / "run.json").read_text())
    assert info["stats"]["action"]["sha256"] == base["stats"]["action"]["sha256"]    # same action stats
    # without --stats a robot-only run normalises over the robot data alone: another hash
    assert base["stats"]["keypoint"]["source"] == "computed"
    assert base["stats"]["keypoint"]["sha256"] != info["stats"]["keypoint"]["sha256"]
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(BadInput, match="stats"):
        train(joint_config(datasets["robot"], tmp_path / "bad_run", stats=bad, **FEW))
    assert not (tmp_path / "bad_run").exists()


def _wan_checkpoint(folder, cfg, diffusers: bool, seed: int = 7, corrupt: str | None = None):
    """A tiny Wan2.2-layout DiT checkpoint (original or diffusers names, bf16) for ``cfg``."""
    torch.manual_seed(seed)
    sd = {k: v.to(torch.bfloat16) for k, v in VideoExpert(cfg).state_dict().items() if k != "role_embedding"}
    for v in sd.values():
        v.normal_(0, 0.1)
    if corrupt == "shape":
        sd["blocks.1.ffn.0.weight"] = torch.zeros(3, 3, dtype=torch.bfloat16)
    if corrupt == "name":
        sd["blocks.1.ffn.0.weight_renamed"] = sd.pop("blocks.1.ffn.0.weight")
    if diffusers:
        sd = {wan_to_diffusers_key(k): v for k, v in sd.items()}
    folder.mkdir(parents=True)
    save_file(sd, str(folder / "diffusion_pytorch_model.safetensors"))
    return sd


@pytest.mark.parametrize("diffusers", [False, True])
def test_init_wan22_loads_the_video_expert_and_interpolates_the_keypoint_expert(diffusers, datasets, tmp_path):
    from skelwam_model.weights.wan_io import diffusers_to_wan_key
    cfg = build_model_config("tiny", 42)
    sd = _wan_checkpoint(tmp_path / "wan", cfg, diffusers)
    sd = {diffusers_to_wan_key(k): v for k, v in sd.items()}
    out = tmp_path / "run"
    # --mode action keeps the MoT frozen: its final weights are exactly the initialisation
    train(joint_config(datasets["robot"], out, mode="action", init=f"wan2.2={tmp_path / 'wan'}", **FEW))
    info = json.loads((out / "run.json").read_text())
    assert info["init"]["kind"] == "wan2.2" and len(info["init"]["sha256"]) == 64
    assert info["init"]["path"] == str((tmp_path / "wan").resolve())
    weights = load_file(str(out / "model.safetensors"))
    for key, value in sd.items():
        assert torch.equal(weights[f"mot.video.{key}"], value.float()), key
    # Keypoint Expert from the Video Expert by interpolation (the wider tensors resampled)
    from skelwam_model.weights.init_interp import resample_tensor
    want, _ = resample_tensor(sd["blocks.0.ffn.2.bias"].float(), (cfg.keypoint.dim,))
    assert torch.allclose(weights["mot.keypoint.blocks.0.ffn.2.bias"], want)
    assert torch.equal(weights["action_expert.video_patch_embedding.weight"], sd["patch_embedding.weight"].float())


@pytest.mark.parametrize("corrupt,match", [("shape", "blocks.1.ffn.0.weight: shape"),
                                           ("name", "blocks.1.ffn.0.weight: the checkpoint has no such tensor")])
def test_init_mismatch_is_one_line_naming_the_first_tensor(corrupt, match, datasets, tmp_path):
    cfg = build_model_config("tiny", 42)
    _wan_checkpoint(tmp_path / "wan", cfg, diffusers=False, corrupt=corrupt)
    with pytest.raises(BadInput, match=match) as err:
        train(joint_config(datasets["robot"], tmp_path / "run", init=f"wan2.2={tmp_path / 'wan'}", **FEW))
    assert "\n" not in str(err.value)
    assert not (tmp_path / "run").exists()                 # refused before anything is written


def test_init_from_a_run_continues_its_mot_into_an_action_stage(joint_run, datasets, tmp_path):
    out = tmp_path / "action"
    train(joint_config(datasets["robot"], out, mode="action", init=str(joint_run.run), **FEW))
    src = load_file(str(joint_run.run / "model.safetensors"))
    new = load_file(str(out / "model.safetensors"))
    mot = [k for k in src if k.startswith("mot.")]
    assert mot and all(torch.equal(src[k], new[k]) for k in mot)
    assert not torch.equal(src["action_expert.head.head.weight"], new["action_expert.head.head.weight"])
    info = json.loads((out / "run.json").read_text())
    assert info["init"]["kind"] == "run" and info["stats"]["keypoint"]["source"] == str(joint_run.run.resolve())
    assert info["keypoint_stats"] == json.loads((joint_run.run / "run.json").read_text())["keypoint_stats"]
    with pytest.raises(BadConfig, match="init"):
        joint_config(datasets["robot"], tmp_path / "x", mode="action")
    with pytest.raises(BadInput, match="mot.keypoint"):    # a skeleton MoT does not fit an rgb model
        train(joint_config(datasets["robot"], tmp_path / "y", condition="rgb", init=str(joint_run.run), **FEW))


def test_threads_are_set_before_training_and_not_part_of_the_identity(datasets, tmp_path):
    cfg = joint_config(datasets["robot"], tmp_path / "t", threads=1, **FEW)
    assert "threads" not in cfg.identity_json() and cfg.identity_json()["condition"] == "skeleton"
    with pytest.raises(BadConfig, match="threads"):
        joint_config(datasets["robot"], tmp_path / "t", threads=0)
    with pytest.raises(BadConfig, match="condition"):
        joint_config(datasets["robot"], tmp_path / "t", condition="depth")


def test_cli_experiment_options_fail_in_one_line(datasets, tmp_path):
    from typer.testing import CliRunner

    from skelpipe.cli import app
    _wan_checkpoint(tmp_path / "wan", build_model_config("tiny", 42), diffusers=True, corrupt="shape")
    base = ["train", "--robot", str(datasets["robot"]), "--steps", "1", "--quiet"]
    cases = [(["--out", str(tmp_path / "a"), "--init", f"wan2.2={tmp_path / 'wan'}"], "blocks.1.ffn.net.0.proj.weight: shape"),
             (["--out", str(tmp_path / "b"), "--condition", "depth"], "condition"),
             (["--out", str(tmp_path / "c"), "--init", str(tmp_path)], "init"),
             (["--out", str(tmp_path / "d"), "--mode", "action"], "--init")]
    for extra, needle in cases:
        result = CliRunner().invoke(app, base + extra)
        assert result.exit_code == 2, result.output
        lines = [l for l in result.output.splitlines() if l.strip()]
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in result.output, result.output
        assert not (tmp_path / extra[1]).exists()
