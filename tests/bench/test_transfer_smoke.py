"""``skelpipe bench transfer --smoke``: the whole protocol runs (world, stats, trained VAE, block
probe, joint and cotrain runs, open-loop rows with baselines, closed-loop rollouts of every policy,
report), the sanity rows tell success from failure, the wrong-goal oracle fails where the goal
moved, the oracle-keypoint rows act on the scripted keypoints, learned rollouts are deterministic
under a seed, and a rerun resumes to the same table.

The world-level properties (oracle succeeds, random fails, identical frames for identical states)
are asserted on the simulator in test_bench_rollout.py; here they are asserted on what the
protocol reports. The learned numbers of a 20-step smoke run mean nothing and are not checked."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from skelpipe.bench.learned_policy import chunk_rows
from skelpipe.bench.protocol import ORACLE_KP, SANITY, RolloutJob, TransferConfig, run_rollout_job
from skelpipe.bench.report import two_level_ci


def _transfer(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "skelpipe.cli", "bench", "transfer", "--out", str(out), "--smoke",
                           "-q", *extra], capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("transfer") / "smoke"
    proc = _transfer(out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


def test_smoke_sanity_rows_and_files(smoke):
    cfg = TransferConfig.smoke_config(smoke)
    res = json.loads((smoke / "results.json").read_text())
    table = res["table"]
    assert list(table) == list(SANITY) + ["joint", "cotrain", "joint" + ORACLE_KP, "cotrain" + ORACLE_KP]
    for var in cfg.variations:
        assert table["oracle"][var]["sr"]["mean"] == 100.0                    # the task is solvable
        assert table["random"][var]["sr"]["mean"] == 0.0                      # and not by chance
    assert table["wrong_goal"]["workspace"]["sr"]["mean"] == 100.0            # the demos' goal is the goal there
    assert table["wrong_goal"]["pad_moved"]["sr"]["mean"] == 0.0              # ... and wrong where the pad moved
    assert res["robot_missing"] == {"pad_moved": True}
    assert len(res["rollouts"]) == len(table) * cfg.seeds * len(cfg.tasks) * len(cfg.variations)
    assert all(len(r["rollouts"]) == cfg.rollouts for r in res["rollouts"])
    assert not any(x["stages"]["grasped"] for r in res["rollouts"] if r["policy"] == "random" for x in r["rollouts"])
    checks = {p["check"]: p for p in res["preconditions"]}
    assert checks["scripted oracle SR on every variation"]["ok"]
    assert any(c.startswith("wrong-goal SR on pad_moved") and p["ok"] for c, p in checks.items())
    # open loop: every run, every variation, the model beside its baselines at the same cells
    assert len(res["open_loop"]) == len(cfg.variants) * cfg.seeds
    ol = res["open_loop_table"]
    for var in cfg.variations:
        for row in ("joint", "cotrain", "copy", "mean_demo"):
            for metric in ("keypoint.u", "keypoint.v", "action.ee_position"):
                assert np.isfinite(ol[row][var][metric]["mean"]), (row, var, metric)
        assert ol["copy"][var]["video.latent_mse"]["mean"] > 0
        assert ol["joint_on_recorded_keypoints"][var]["action.ee_position"]["mean"] > 0
        # the recorded future is the floor of the goal error: the grasp point at the nearest clip frame
        assert ol["truth"][var]["goal.grasp.true"]["mean"] < 0.03
    truth = ol["truth"]["pad_moved"]
    assert truth["goal.place.demo"]["mean"] > 0.15 > truth["goal.place.true"]["mean"]   # the goals differ there
    probe = res["probe"]
    assert set(probe) >= {"overlay", "rgb", "block_px_in_preset_frames"} and probe["overlay"]["probe_m"] > 0
    assert (smoke / "transfer.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (smoke / "table.md").read_text()
    assert "robot only (joint)" in md and "Preconditions" in md and "Goal error at the scripted place" in md
    # the seen rollouts by where the block starts: every rollout in one band, the oracle solving each
    bands = res["by_block_position"]
    assert [sum(c["rollouts"] for c in bands[p]) for p in table] == [cfg.rollouts * cfg.seeds] * len(table)
    assert all(c["successes"] == c["rollouts"] for c in bands["oracle"]) and "where the block starts" in md
    run = json.loads((smoke / "runs" / "cotrain-s0" / "run.json").read_text())
    joint = json.loads((smoke / "runs" / "joint-s0" / "run.json").read_text())
    assert run["config"]["condition"] == "skeleton" and run["config"]["encoders"] == joint["config"]["encoders"]


def test_oracle_keypoints_reach_the_action_expert(smoke):
    rollouts = {(r["policy"], r["variation"]): r["rollouts"] for r in json.loads((smoke / "results.json").read_text())
                ["rollouts"]}
    for var in ("workspace", "pad_moved"):
        own = [x["actions_sha"] for x in rollouts[("joint", var)]]
        oracle = [x["actions_sha"] for x in rollouts[("joint" + ORACLE_KP, var)]]
        assert not set(own) & set(oracle)       # the same run acts differently on the scripted keypoints


def test_learned_rollouts_are_deterministic_and_a_rerun_resumes(smoke, tmp_path):
    cfg = TransferConfig.smoke_config(smoke)
    for policy in ("cotrain", "cotrain" + ORACLE_KP):
        first = json.loads((smoke / "rollouts" / f"{policy}-s0-pick_place-workspace.json").read_text())
        again = run_rollout_job(cfg, RolloutJob(policy, 0, "pick_place", "workspace", tmp_path))
        assert [x["actions_sha"] for x in again["rollouts"]] == [x["actions_sha"] for x in first["rollouts"]]
        assert [x["stages"] for x in again["rollouts"]] == [x["stages"] for x in first["rollouts"]]
    table = (smoke / "table.md").read_bytes()
    (smoke / "table.md").unlink()
    assert _transfer(smoke).returncode == 0                                   # everything is skipped
    assert (smoke / "table.md").read_bytes() == table


def test_chunk_rows_follow_the_time_base():
    assert chunk_rows(73, 30.0, 10, 0.8).tolist() == [0, 3, 6, 9, 12, 15, 18, 21]   # 30 Hz chunk, 10 Hz world
    assert chunk_rows(37, 10.0, 10, 5.0).tolist() == list(range(37))                # never past the chunk
    assert chunk_rows(73, 30.0, 10, 0.01).tolist() == [0]


def test_two_level_interval():
    same = [np.ones(5), np.ones(5)]
    assert two_level_ci(same) == (1.0, 1.0)
    lo, hi = two_level_ci([np.array([1, 1, 0, 0.]), np.array([1, 0, 0, 0.])])
    assert 0.0 <= lo < 0.375 < hi <= 1.0


@pytest.mark.parametrize("args,needle", [(["--missing", "nowhere"], "nowhere"),
                                         (["--rig", "{tmp}/no_rig.yaml"], "no_rig.yaml"),
                                         (["--embodiment", "no_such_robot"], "no_such_robot"),
                                         (["--quick", "--smoke"], "--quick")])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, needle):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    proc = subprocess.run([sys.executable, "-m", "skelpipe.cli", "bench", "transfer", "--out", str(tmp_path / "x"),
                           *args], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0 and needle in proc.stderr, proc.stderr
    assert not (tmp_path / "x").exists()


def test_view_rollout_of_a_folder_without_results_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "skelpipe.cli", "bench", "view-rollout", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0 and "results.json" in proc.stderr


def test_view_rollout_reruns_the_same_rollout_into_rerun(smoke, tmp_path):
    from rerun.chunk import RrdReader

    from skelpipe.bench.record import record_rollout

    cfg = TransferConfig.smoke_config(smoke)
    saved = json.loads((smoke / "rollouts" / "cotrain-s0-pick_place-pad_moved.json").read_text())["rollouts"][0]
    info = record_rollout(cfg, "cotrain", 0, "pick_place", "pad_moved", 0, tmp_path / "r.rrd")
    assert info["actions_sha"] == saved["actions_sha"] and info["steps"] == saved["steps"]
    chunks = [c for c in RrdReader(tmp_path / "r.rrd").stream().to_chunks() if not c.is_static]
    entities = {c.entity_path for c in chunks}
    assert "/world/camera/image" in entities and "/series/block_z" in entities
    assert any(e.startswith("/world/camera/image/predicted_from_t0") for e in entities)   # the sampled future
    observed = [c for c in chunks if c.entity_path == "/world/camera/image/observed/skeleton"]
    frames = {f for c in observed for f in c.to_record_batch().column("frame_index").to_pylist()}
    assert frames == set(range(saved["steps"] + 1))                                       # every executed state
