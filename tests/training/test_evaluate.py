"""``evaluate``: the metric math on known errors and on the ground truth itself, a trained run
against an untrained one, batch-size invariance, and the CLI on a held-out dataset
(skelwam_model/inference/{metrics,evaluate}.py, skelpipe/stages/evaluate.py)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch
from safetensors.torch import save_file
from train_configs import joint_config

from skelpipe.dataset import DatasetReader
from skelpipe.errors import BadConfig
from skelpipe.rotation6d import rotation_6d
from skelwam_model.data.cache import DatasetCache, EncoderSpec, build_text_encoder, build_vae
from skelwam_model.data.clips import action_indices, clip_frame_indices
from skelwam_model.inference import metrics as M
from skelwam_model.inference.config import EvaluateConfig, parse_episodes
from skelwam_model.inference.evaluate import clip_errors, evaluate
from skelwam_model.modeling.model import SkelWAM
from skelwam_model.weights.checkpoints import model_config_from_json


@pytest.fixture(scope="module")
def eval_run(robot_split, tmp_path_factory):
    """A joint run trained enough (200 steps) to beat its initialisation on its own clips."""
    from skelwam_model.training.train import train
    out = tmp_path_factory.mktemp("eval_runs") / "trained"
    train(joint_config(robot_split["train"], out, steps=200, batch_size=8, lr=3e-3, checkpoint_every=200))
    return out


@pytest.fixture(scope="module")
def untrained_run(eval_run, tmp_path_factory):
    """The same run folder with the model as initialised (seed 0) instead of trained."""
    out = tmp_path_factory.mktemp("eval_runs") / "untrained"
    shutil.copytree(eval_run, out, ignore=shutil.ignore_patterns("checkpoints", "eval"))
    info = json.loads((out / "run.json").read_text())
    torch.manual_seed(0)
    save_file(SkelWAM(model_config_from_json(info["model"])).state_dict(), str(out / "model.safetensors"))
    return out


def names(reader: DatasetReader) -> tuple[str, ...]:
    return tuple(reader.info["features"]["action"]["names"])


# ---- metric math --------------------------------------------------------------------------------

def test_action_parts_come_from_the_dataset_names(robot_split):
    reader = DatasetReader(robot_split["train"])
    parts = M.ActionParts.from_names(names(reader), reader.episode_meta(0)["action"]["layout"])
    n = names(reader)
    assert [n[i] for i in parts.position[0]] == ["left.ee.x", "left.ee.y", "left.ee.z"]
    assert [n[i] for i in parts.rotation[1]] == [f"right.ee.{c}" for c in ("r11", "r21", "r31", "r12", "r22", "r32")]
    assert len(parts.joints) == 24 and all(".ee." not in n[i] for i in parts.joints)
    joints_only = M.ActionParts.from_names(("left.j1", "left.j2"), "joints")
    assert joints_only.position == () and joints_only.joints == (0, 1) and joints_only.joint_metric == "joints"


def test_metrics_measure_known_errors_in_their_units(robot_split):
    reader = DatasetReader(robot_split["train"])
    parts = M.ActionParts.from_names(names(reader), "ee_pose")
    gt = reader.column(0, "action")[:10].astype(np.float64)
    pred = gt.copy()
    for pos in parts.position:
        pred[:, pos[0]] += 0.012                                                  # 12 mm along x
    angle = np.radians(30.0)
    rz = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    for rot in parts.rotation:
        from skelpipe.rotation6d import rotation_from_6d
        pred[:, list(rot)] = rotation_6d(rotation_from_6d(gt[:, list(rot)]) @ rz)  # 30 deg about z
    pred[:, list(parts.joints)] += 0.1
    valid = np.arange(10) < 7
    err = M.action_errors(pred, gt, valid, parts)
    assert np.allclose(err["ee_position"][:7], 12.0) and np.isnan(err["ee_position"][7:]).all()
    assert np.allclose(err["ee_rotation"][:7], 30.0, atol=1e-3)
    assert np.allclose(err["hand_joints"][:7], 0.1)

    kp = reader.keypoints(0)[:13].astype(np.float64)
    pkp = kp.copy()
    pkp[..., 0] += 0.01
    pkp[..., 1] -= 0.02
    pkp[..., 2] += 0.005
    pkp[:, 0, :, 3] = 1.0 - pkp[:, 0, :, 3]                                       # left hand validity flipped
    frame_valid = np.arange(13) < 12
    e = M.keypoint_errors(pkp, kp, frame_valid, (360, 480))
    ok = (kp[:12, ..., 3] > 0.5).any(axis=(1, 2))
    assert np.allclose(e["u"][:12][ok], 4.8) and np.allclose(e["v"][:12][ok], 7.2) and np.allclose(e["d"][:12][ok], 5.0)
    assert np.allclose(e["validity_accuracy"][:12], 0.5) and np.isnan(e["validity_accuracy"][12])
    assert np.allclose(M.latent_mse(np.ones((4, 3, 2, 2)), np.zeros((4, 3, 2, 2)), np.array([0, 1, 1], bool)),
                       [np.nan, 1.0, 1.0], equal_nan=True)


def test_bootstrap_interval_is_seeded_and_brackets_the_mean():
    values = np.array([1.0, 2.0, 4.0, 8.0, np.nan])
    lo, hi = M.bootstrap_ci(values, seed=3)
    assert (lo, hi) == M.bootstrap_ci(values, seed=3) and lo < 3.75 < hi
    assert M.bootstrap_ci(np.array([2.5]), seed=0) == (2.5, 2.5)


def test_ground_truth_future_scores_exactly_zero(eval_run, robot_split):
    """The recorded future fed through the metric code (real dataset, real cached latents)."""
    info = json.loads((eval_run / "run.json").read_text())
    clip = model_config_from_json(info["model"]).clip
    root = robot_split["heldout"]
    reader = DatasetReader(root)
    spec = EncoderSpec.from_json(info["config"]["encoders"])
    vae, vae_id = build_vae(spec, 4)
    text, text_id = build_text_encoder(spec, 32, 8)
    cache = DatasetCache(root, clip, vae_id, text_id, 1, "float32")
    cache.encode(vae, text)
    parts = M.ActionParts.from_names(names(reader), "ee_pose")
    raw_kp, raw_a = reader.keypoints(0), reader.column(0, "action")
    length = len(raw_kp)
    for anchor in (0, 20, length - 30):                                      # the last one runs past the end
        a_idx, k_idx = action_indices(anchor, clip), clip_frame_indices(anchor, clip)
        gt_a = np.where((a_idx < length)[:, None], raw_a[np.minimum(a_idx, length - 1)], 0.0)
        gt_k = np.where((k_idx < length)[:, None, None, None], raw_kp[np.minimum(k_idx, length - 1)], 0.0)
        latents, latent_valid = cache.latents(0, anchor)
        errors = clip_errors(gt_a, gt_k, latents, raw_a, raw_kp, anchor, clip, parts, (360, 480), latents,
                             latent_valid)
        assert set(errors) == {"action.ee_position", "action.ee_rotation", "action.hand_joints", "keypoint.u",
                               "keypoint.v", "keypoint.d", "keypoint.validity_accuracy", "video.latent_mse"}
        for name, values in errors.items():
            finite = values[np.isfinite(values)]
            assert finite.size > 0, name
            assert np.all(finite == (1.0 if name == "keypoint.validity_accuracy" else 0.0)), name
        assert np.isnan(errors["action.ee_position"][a_idx >= length]).all()
        assert np.isnan(errors["keypoint.u"][0])                              # the observed frame is not scored


def test_parse_episodes():
    assert parse_episodes("3,5-9") == (3, 5, 6, 7, 8, 9) and parse_episodes(None) is None
    with pytest.raises(BadConfig, match="episodes"):
        parse_episodes("3-x")


# ---- evaluating runs ------------------------------------------------------------------------------

def test_trained_run_beats_an_untrained_run_on_its_training_clips(eval_run, untrained_run, robot_split, tmp_path):
    trained = evaluate(EvaluateConfig(eval_run, (robot_split["train"],), out=tmp_path / "a", quiet=True))
    untrained = evaluate(EvaluateConfig(untrained_run, (robot_split["train"],), out=tmp_path / "b", quiet=True))
    assert trained.anchors == untrained.anchors == 20                        # 2 episodes x 60 frames / stride 6
    for name in ("action.ee_position", "action.ee_rotation", "action.hand_joints", "keypoint.u", "keypoint.v",
                 "keypoint.d", "video.latent_mse"):
        assert trained.metrics[name]["mean"] < untrained.metrics[name]["mean"], name
    accuracy = "keypoint.validity_accuracy"
    assert trained.metrics[accuracy]["mean"] > untrained.metrics[accuracy]["mean"]
    ee = trained.metrics["action.ee_position"]
    assert ee["unit"] == "mm" and ee["ci95"][0] <= ee["mean"] <= ee["ci95"][1]
    assert [(r["episode"], r["anchors"]) for r in trained.per_episode] == [(0, 10), (1, 10)]
    assert len(trained.per_step["action.ee_position"]) == 73 and len(trained.per_step["keypoint.u"]) == 13


def test_numbers_do_not_depend_on_the_batch_size_and_reruns_are_identical(eval_run, robot_split, tmp_path):
    cfg = dict(run=eval_run, datasets=(robot_split["heldout"],), anchor_stride=4, seed=5, quiet=True)
    one = evaluate(EvaluateConfig(**cfg, batch_size=1, out=tmp_path / "b1"))
    seven = evaluate(EvaluateConfig(**cfg, batch_size=7, out=tmp_path / "b7"))
    again = evaluate(EvaluateConfig(**cfg, batch_size=7, out=tmp_path / "b7b"))
    assert one.anchors == seven.anchors == 15
    for name, m in one.metrics.items():       # float32 kernels may reorder sums with the batch: 1e-6 relative
        assert np.isclose(m["mean"], seven.metrics[name]["mean"], rtol=1e-6, atol=1e-9), name
        assert np.allclose(one.per_step[name], seven.per_step[name], rtol=1e-6, atol=1e-9, equal_nan=True), name
    for kind in ("json", "md", "png"):
        assert seven.files[kind].read_bytes() == again.files[kind].read_bytes(), kind
    other_seed = evaluate(EvaluateConfig(**{**cfg, "seed": 6}, batch_size=7, out=tmp_path / "s6"))
    assert other_seed.metrics["action.ee_position"]["mean"] != seven.metrics["action.ee_position"]["mean"]


def test_cli_evaluates_a_heldout_episode_with_worst_anchor_recordings(eval_run, robot_split, tmp_path):
    out = tmp_path / "ev"
    proc = subprocess.run([sys.executable, "-m", "skelpipe.cli", "evaluate", str(eval_run), "--dataset",
                           str(robot_split["heldout"]), "--episodes", "0", "--anchor-stride", "12", "--out", str(out),
                           "--rrd", "--worst", "2"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "action.ee_position:" in proc.stderr and "anchors/s" in proc.stderr
    report = json.loads((out / "eval.json").read_text())
    assert report["datasets"][0]["episodes"] == [0] and report["anchors"] == 5
    assert report["datasets"][0]["frame_size"] == [360, 480]
    assert report["units"]["keypoint.d"] == "mm" and report["units"]["action.ee_rotation"] == "deg"
    assert len(report["worst_anchors"]) == 2
    values = [w["value"] for w in report["worst_anchors"]]
    assert values == sorted(values, reverse=True)
    for w in report["worst_anchors"]:
        assert (out / "worst" / f"heldout_ep0_t{w['anchor']}.rrd").stat().st_size > 0
    md = (out / "eval.md").read_text()
    assert "| action.ee_position | mm |" in md and "| heldout | 0 | 5 |" in md
    assert (out / "eval.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_bad_input_is_one_line(eval_run, robot_split, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "skelpipe.cli", "evaluate", str(eval_run), "--dataset",
                           str(robot_split["heldout"]), "--episodes", "4", "--out", str(tmp_path / "x"), "-q"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "out of range" in proc.stderr
    assert not (tmp_path / "x").exists()


def test_evaluate_follows_the_run_condition_and_data_without_actions(eval_run, robot_split, datasets, tmp_path):
    from skelwam_model.training.train import train
    run = tmp_path / "rgb_run"
    train(joint_config(robot_split["train"], run, steps=2, checkpoint_every=2, condition="rgb"))
    rgb = evaluate(EvaluateConfig(run, (robot_split["heldout"],), anchor_stride=12, out=tmp_path / "rgb", quiet=True))
    assert set(rgb.metrics) == {"action.ee_position", "action.ee_rotation", "action.hand_joints", "video.latent_mse"}
    assert json.loads(rgb.files["json"].read_text())["condition"] == "rgb"
    human = evaluate(EvaluateConfig(eval_run, (datasets["human"],), anchor_stride=24, out=tmp_path / "h", quiet=True))
    assert not any(name.startswith("action.") for name in human.metrics)
    assert {"keypoint.u", "keypoint.v", "keypoint.d", "keypoint.validity_accuracy"} <= set(human.metrics)


def test_a_dataset_of_another_fps_is_evaluated_at_the_control_rate(eval_run, robot_split, tmp_path):
    """A 15 fps recording of the held-out motion: anchors and steps count 30 Hz control steps."""
    from skelpipe.robot.synth import SynthSpec, write_synthetic_bag
    from skelpipe.stages.ingest_robot import IngestRobotConfig
    from skelpipe.stages.ingest_robot import run_ingest_robot as ingest
    from skelpipe.stages.render_overlay import RenderOverlayConfig
    from skelpipe.stages.render_overlay import run_render_overlay as render
    from skelwam_model.data.timebase import control_length

    bag = write_synthetic_bag(tmp_path / "bag", SynthSpec(embodiment="fr3_xhand", fmt="ros2_mcap", duration_s=2.0,
                                                          fps=15, width=480, height=360, seed=3)).path
    ingest(IngestRobotConfig(bags=(bag,), embodiment="fr3_xhand", out=tmp_path / "slow", quiet=True, workers=1))
    render(RenderOverlayConfig(tmp_path / "slow", width=128, height=128, quiet=True, workers=1))
    reader = DatasetReader(tmp_path / "slow")
    assert reader.fps == 15
    steps = control_length(int(reader.episodes[0]["length"]), 15, 30.0)
    result = evaluate(EvaluateConfig(eval_run, (tmp_path / "slow",), anchor_stride=6, out=tmp_path / "e", quiet=True))
    assert result.anchors == len(range(0, steps, 6)) and steps > int(reader.episodes[0]["length"])
    ee = result.metrics["action.ee_position"]["mean"]
    assert np.isfinite(ee) and 0 < ee < 1000                                # mm, a recorded-scale error
