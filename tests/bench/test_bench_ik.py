"""Batched arm IK: reachable targets within 1 mm / 0.5 degrees (checked with yourdfpy FK), and
unreachable ones reported."""

from __future__ import annotations

import numpy as np
import yourdfpy

from skelpipe.bench.ik import joint_limits


def _yourdfpy_hand_pose(emb, q: np.ndarray) -> np.ndarray:
    arm, hand = emb.arms["right"], emb.hands["right"]
    u = yourdfpy.URDF.load(str(arm.urdf), load_meshes=False, build_scene_graph=True)
    u.update_cfg(dict(zip(arm.joint_names, q)))
    return arm.base_pose @ u.get_transform(arm.flange_link, u.base_link) @ hand.mount


def test_reachable_targets_are_reached_within_tolerance(robot):
    ik = robot.ik
    rng = np.random.default_rng(0)
    lim = joint_limits(robot.emb.arms["right"].urdf, robot.emb.arms["right"].joint_names)
    home = ik.home
    q_true = np.clip(home + rng.uniform(-0.5, 0.5, (24, 7)), lim[:, 0] + 0.05, lim[:, 1] - 0.05)
    targets = np.stack([_yourdfpy_hand_pose(robot.emb, q) for q in q_true])
    res = ik.solve(targets)
    assert res.reached.all()
    assert (res.q >= lim[:, 0] - 1e-9).all() and (res.q <= lim[:, 1] + 1e-9).all()
    # independent FK of the solution
    got = np.stack([_yourdfpy_hand_pose(robot.emb, q) for q in res.q])
    pos = np.linalg.norm(got[:, :3, 3] - targets[:, :3, 3], axis=1)
    cos = (np.einsum("bij,bij->b", got[:, :3, :3], targets[:, :3, :3]) - 1) / 2
    rot = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert pos.max() <= 1e-3 and rot.max() <= 0.5


def test_unreachable_targets_are_reported(robot):
    far = np.eye(4)
    far[:3, 3] = [1.6, -0.35, 0.3]  # beyond the FR3's 0.855 m reach
    near = robot.acting_pose(robot.home_state()[None])[0]
    res = robot.ik.solve(np.stack([far, near]))
    assert res.reached.tolist() == [False, True]
    assert res.pos_err_m[0] > 0.5 and res.pos_err_m[1] <= 1e-3


def test_scripted_plans_are_reachable(robot, robot_planner):
    from skelpipe.bench.world import VARIATIONS, episode_rng, sample_scene

    for var in VARIATIONS:
        scene = sample_scene("pick_place", var, episode_rng(3, var))
        plan = robot_planner.plan(scene)
        rows, res = robot.states_for(plan.poses, robot.hand.closure_joints(plan.closure))
        assert res.reached.all(), var
        np.testing.assert_allclose(robot.acting_pose(rows)[:, :3, 3], plan.poses[:, :3, 3], atol=1e-3)
