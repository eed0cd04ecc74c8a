"""Closed-loop rollouts: the oracle succeeds, the wrong-goal oracle fails exactly where a variation
changes the goal, random actions do not succeed, replay ignores the scene, rollouts are
deterministic under a seed, and observations use the real FK / overlay code."""

from __future__ import annotations

import numpy as np
import pytest

from skelpipe.bench.robot_demo import plan_robot_demo
from skelpipe.bench.rollout import (
    OraclePolicy,
    RandomPolicy,
    ReplayPolicy,
    RobotWorldEnv,
    WrongGoalPolicy,
    fk_keypoints,
    rollout,
    start_pose,
)
from skelpipe.bench.world import VARIATIONS, episode_rng, sample_scene


def env_for(robot, rig, task, variation, seed):
    scene = sample_scene(task, variation, episode_rng(seed, "eval-scene", variation))
    return RobotWorldEnv(robot, rig, scene, "test", overlay_size=128)


@pytest.mark.parametrize("task,variation", [("pick_place", v) for v in VARIATIONS] + [("reach_grasp", "swapped")])
def test_oracle_succeeds_wrong_goal_fails_where_the_goal_moved(robot, rig, robot_planner, task, variation):
    env = env_for(robot, rig, task, variation, 11)
    start = start_pose(robot_planner, env.scene, episode_rng(11, "start"))
    good = rollout(env, OraclePolicy(env, robot_planner), start, max_steps=110)
    assert good.success and good.psr(task) == 1.0
    wrong = rollout(env, WrongGoalPolicy(env, robot_planner), start, max_steps=110)
    goal_moved = variation == "swapped" or (task == "pick_place" and variation in ("pad_moved", "platform"))
    assert wrong.success is not goal_moved
    if variation == "swapped":                   # it grasps at the green block: nothing is lifted
        assert not wrong.stages["lifted"]


@pytest.mark.parametrize("task,variation", [("pick_place", "workspace"), ("reach_grasp", "swapped")])
def test_random_actions_do_not_grasp(robot, rig, robot_planner, task, variation):
    env = env_for(robot, rig, task, variation, 11)
    start = start_pose(robot_planner, env.scene, episode_rng(11, "start"))
    bad = rollout(env, RandomPolicy(env, seed=3), start, max_steps=60)
    assert not bad.success and not bad.stages["grasped"] and bad.steps == 60


def test_rollouts_are_deterministic_under_a_seed(robot, rig):
    env = env_for(robot, rig, "pick_place", "workspace", 2)
    T0 = robot.acting_pose(robot.home_state()[None])[0]
    a = rollout(env, RandomPolicy(env, seed=5), T0, max_steps=24, seed=9)
    frame_a = env.reset(T0).rgb
    b = rollout(env, RandomPolicy(env, seed=5), T0, max_steps=24, seed=9)
    frame_b = env.reset(T0).rgb
    c = rollout(env, RandomPolicy(env, seed=5), T0, max_steps=24, seed=10)
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.states, b.states)
    assert not np.array_equal(a.actions, c.actions)
    assert np.array_equal(frame_a, frame_b)
    assert a.states.shape == (25, robot.n_state) and a.actions.shape == (24, 42)


def test_replay_ignores_the_observation(robot, rig, robot_planner):
    demo_scene = sample_scene("pick_place", "workspace", episode_rng(4, "demo"))
    demo = plan_robot_demo(robot, robot_planner, demo_scene, episode_rng(4, "s"))
    env = RobotWorldEnv(robot, rig, demo_scene, "test")
    actions = env.codec.encode(demo.rows[1:], env.rig_model)
    start = robot.acting_pose(demo.rows[:1])[0]
    same = rollout(env, ReplayPolicy(actions), start, max_steps=len(actions))
    assert same.success  # replaying the demo in its own scene reproduces it
    moved = RobotWorldEnv(robot, rig, sample_scene("pick_place", "beyond", episode_rng(4, "demo")), "test")
    other = rollout(moved, ReplayPolicy(actions), start, max_steps=len(actions))
    assert not other.success and not other.stages["grasped"]
    np.testing.assert_array_equal(other.actions[:same.steps], same.actions)  # the same rows, whatever the scene


def test_observation_keypoints_and_overlay(robot, rig):
    env = env_for(robot, rig, "reach_grasp", "workspace", 0)
    obs = env.reset(robot.acting_pose(robot.home_state()[None])[0])
    kp = obs.keypoints
    assert kp.shape == (2, 21, 4) and kp[..., 3].all()
    np.testing.assert_array_equal(kp, fk_keypoints(env.rig_model, rig, obs.state[None])[0])
    assert obs.rgb.shape == (480, 480, 3) and obs.overlay.shape == (128, 128, 3)
    assert not np.array_equal(obs.overlay, np.zeros_like(obs.overlay))
