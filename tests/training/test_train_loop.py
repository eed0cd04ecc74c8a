"""The training loop on stage-made datasets: losses fall, resume is exact, cotraining mixes at the
ratio and its Action-Expert stage leaves the MoT untouched (skelwam_model/training/train.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from matplotlib.image import imread
from safetensors import safe_open
from safetensors.torch import load_file
from train_configs import COTRAIN_STEPS, JOINT_STEPS, cotrain_config, joint_config

from skelpipe.errors import BadConfig, BadInput
from skelwam_model.training.metrics import read_metrics
from skelwam_model.training.train import lr_factor, train


def _train_rows(run, stage=None):
    return [r for r in read_metrics(run) if r["kind"] == "train" and (stage is None or r["stage"] == stage)]


def test_joint_losses_decrease(joint_run):
    assert joint_run.steps_done == JOINT_STEPS
    # the fixed evaluation batch (same clips, same noise) before and after training
    assert joint_run.eval_last["loss"] < 0.8 * joint_run.eval_first["loss"]
    for term in ("video", "keypoint", "action"):
        assert joint_run.eval_last[term] < joint_run.eval_first[term], term
    losses = [r["loss"] for r in _train_rows(joint_run.run)]
    assert len(losses) == JOINT_STEPS
    assert np.mean(losses[-10:]) < np.mean(losses[:10])


def test_run_folder_holds_safetensors_checkpoints_metrics_and_curves(joint_run):
    run = joint_run.run
    assert (run / "checkpoints" / "latest").read_text().strip() == f"step_{JOINT_STEPS:07d}"
    ckpt = run / "checkpoints" / "step_0000025"
    weights = load_file(str(ckpt / "model.safetensors"))
    assert "mot.video.patch_embedding.weight" in weights and "action_expert.head.head.weight" in weights
    with safe_open(str(ckpt / "optimizer.safetensors"), framework="pt") as f:
        keys = list(f.keys())
        groups = json.loads(f.metadata()["param_groups"])
    assert any(k.endswith("::exp_avg_sq") for k in keys) and groups[0]["betas"] == [0.9, 0.95]
    state = json.loads((ckpt / "state.json").read_text())
    assert state["step"] == 25 and state["sampler"]["draws"] == 25 * 4
    stats = json.loads((run / "keypoint_stats.json").read_text())
    assert stats["units"] == ["1", "1", "m"] and 0.1 < stats["mean"][2] < 3.0      # depth in metres
    actions = json.loads((run / "action_stats.json").read_text())
    assert len(actions["names"]) == 42 and actions["names"][0] == "left.ee.x"
    png = imread(run / "loss_curves.png")
    assert png.shape[0] > 100 and png.shape[1] > 100
    # learning rate: linear warm-up then cosine decay (5 % of 50 steps = 2-3 warm-up steps)
    lrs = [r["lr"] for r in _train_rows(run)]
    assert lrs[0] < lrs[2] and lrs[2] == pytest.approx(1e-3 * lr_factor(2, JOINT_STEPS, 0.05))
    assert lrs[-1] < 0.01 * max(lrs)


def test_resume_at_step_25_reproduces_the_uninterrupted_run(joint_run, datasets, tmp_path):
    out = tmp_path / "interrupted"
    half = train(joint_config(datasets["robot"], out, stop_after=25))
    assert half.steps_done == 25 and not (out / "model.safetensors").exists()
    with pytest.raises(BadConfig, match="resume"):
        train(joint_config(datasets["robot"], out))                       # no silent overwrite
    with pytest.raises(BadConfig, match="lr"):
        train(joint_config(datasets["robot"], out, resume=True, lr=5e-4))
    resumed = train(joint_config(datasets["robot"], out, resume=True))
    assert resumed.steps_done == JOINT_STEPS
    a = load_file(str(joint_run.run / "model.safetensors"))
    b = load_file(str(out / "model.safetensors"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    oa = load_file(str(joint_run.run / "checkpoints" / "step_0000050" / "optimizer.safetensors"))
    ob = load_file(str(out / "checkpoints" / "step_0000050" / "optimizer.safetensors"))
    assert all(torch.equal(oa[k], ob[k]) for k in oa)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(read_metrics(out)) == strip(read_metrics(joint_run.run))


def test_resume_from_a_damaged_checkpoint_is_bad_input(datasets, tmp_path):
    out = tmp_path / "damaged"
    train(joint_config(datasets["robot"], out, stop_after=25))
    ckpt = out / "checkpoints" / "step_0000025"
    for name, needle in (("optimizer.safetensors", "optimizer state"), ("model.safetensors", "checkpoint weights"),
                         ("state.json", "checkpoint state")):
        path = ckpt / name
        raw = path.read_bytes()
        path.write_bytes(raw[: len(raw) // 2])
        with pytest.raises(BadInput, match=needle) as err:
            train(joint_config(datasets["robot"], out, resume=True))
        assert err.value.path == str(path)
        path.write_bytes(raw)


def test_cotrain_draws_robot_and_human_at_two_to_one(cotrain_run):
    mot = _train_rows(cotrain_run.run, "mot")
    action = _train_rows(cotrain_run.run, "action")
    assert len(mot) == COTRAIN_STEPS[0] and len(action) == COTRAIN_STEPS[1]
    robot, human = sum(r["robot_clips"] for r in mot), sum(r["human_clips"] for r in mot)
    assert (robot, human) == (60, 30)                                       # 30 steps x 3 clips, 2:1
    assert sum(r["human_clips"] for r in action) == 0 and sum(r["robot_clips"] for r in action) == 60
    assert all(r["action"] == 0 and r["video"] > 0 for r in mot)             # L_V + 2 L_K only
    assert all(r["video"] == 0 and r["keypoint"] == 0 and r["action"] > 0 for r in action)


def test_action_stage_leaves_every_mot_weight_unchanged(cotrain_run):
    ckpts = cotrain_run.run / "checkpoints"
    before = load_file(str(ckpts / f"step_{COTRAIN_STEPS[0]:07d}" / "model.safetensors"))
    after = load_file(str(cotrain_run.run / "model.safetensors"))
    mot = [k for k in before if k.startswith("mot.")]
    assert mot and all(torch.equal(before[k], after[k]) for k in mot)
    changed = [k for k in before if k.startswith("action_expert.") and not torch.equal(before[k], after[k])]
    assert "action_expert.head.head.weight" in changed
    # P_v of the Action Expert is the trained MoT's, frozen through stage 2
    for name in ("weight", "bias"):
        assert torch.equal(after[f"action_expert.video_patch_embedding.{name}"],
                           after[f"mot.video.patch_embedding.{name}"])
    first_mot = load_file(str(ckpts / "step_0000010" / "model.safetensors"))
    assert not torch.equal(first_mot["mot.video.patch_embedding.weight"], before["mot.video.patch_embedding.weight"])


def test_bad_options_name_the_problem(datasets, tmp_path):
    with pytest.raises(BadConfig, match="human"):
        joint_config(datasets["robot"], tmp_path / "a", human=(datasets["human"],))
    with pytest.raises(BadConfig, match="human"):
        joint_config(datasets["robot"], tmp_path / "b", mode="cotrain")
    with pytest.raises(BadInput, match="human dataset"):
        train(joint_config(datasets["human"], tmp_path / "c"))
    with pytest.raises(BadConfig, match="ratio"):
        cotrain_config(datasets["robot"], datasets["human"], tmp_path / "d", ratio=(0, 0))
    assert not (tmp_path / "c").exists()


def test_an_unusable_dataset_is_refused_before_anything_is_written(tmp_path):
    from skelpipe.synthetic import SyntheticEpisode, write_synthetic
    root = tmp_path / "no_actions"                       # a robot-kind dataset without actions
    write_synthetic(root, [SyntheticEpisode(8, 0)])
    with pytest.raises(BadInput, match="action"):
        train(joint_config(root, tmp_path / "run"))
    assert not (tmp_path / "run").exists()


def test_demo_trains_a_few_steps_and_predicts(datasets, tmp_path):
    from skelpipe.stages.train import demo
    files = demo(datasets["robot"], datasets["human"], tmp_path / "demo", steps=3)
    assert files["rrd"].stat().st_size > 0 and files["npz"].is_file()
    rows = _train_rows(files["run"])
    assert [r["stage"] for r in rows] == ["mot"] * 3 + ["action"] * 3
    assert np.load(files["npz"])["actions"].shape == (73, 42)
