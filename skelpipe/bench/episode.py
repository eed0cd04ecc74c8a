"""One scripted episode in the world, for either hand: plan -> hand keypoints -> simulated block
trajectory, plus a lazily rendered frame stream (pure; no files).

``simulate_plan`` is also what the oracle's success is measured with, so a demo is by
construction a successful rollout.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from . import sim
from .render import human_primitives, render_scene
from .script import Plan
from .world import Box, Rig, Scene


@dataclass
class EpisodeTrace:
    """A simulated episode. keypoints: (T, 21, 3) acting-hand keypoints, metres (base frame);
    blocks: the block's box per step; success: the task predicate at the end; stages: PSR stages."""

    scene: Scene
    plan: Plan
    q: np.ndarray
    keypoints: np.ndarray
    blocks: list[Box]
    held: np.ndarray
    success: bool
    stages: dict[str, bool]


def initial_state(scene: Scene, hand_pose: np.ndarray, q: np.ndarray, keypoints: np.ndarray) -> sim.SimState:
    return sim.SimState(np.asarray(hand_pose), np.asarray(q), 0.0, np.asarray(keypoints), scene.block)


def simulate(scene: Scene, hand, poses: np.ndarray, q: np.ndarray, closure: np.ndarray) -> tuple[list[sim.SimState], dict]:
    """Run the simulator through executed hand poses (T, 4, 4), joints (T, n), closures (T,)."""
    kp = hand.keypoints(poses, q)
    state = initial_state(scene, poses[0], q[0], kp[0])
    states, reached = [], False
    for i in range(len(poses)):
        state = sim.step(state, scene, poses[i], q[i], float(closure[i]), kp[i])
        reached = sim.stages_reached(state, scene, reached)["reached"]
        states.append(state)
    return states, sim.stages_reached(state, scene, reached)


def simulate_plan(scene: Scene, hand, plan: Plan) -> EpisodeTrace:
    q = hand.closure_joints(plan.closure)
    states, stages = simulate(scene, hand, plan.poses, q, plan.closure)
    return EpisodeTrace(scene, plan, q, np.stack([s.keypoints for s in states]), [s.block for s in states],
                        np.array([s.held for s in states]), sim.is_success(states[-1], scene), stages)


def human_frames(rig: Rig, trace: EpisodeTrace, hand_length_m: float) -> Iterator[np.ndarray]:
    """Rendered (H, W, 3) uint8 frames of a human-hand episode, one per step."""
    for i, block in enumerate(trace.blocks):
        caps, palms = human_primitives(trace.keypoints[i], trace.plan.poses[i][:3, 1], hand_length_m)
        yield render_scene(rig, trace.scene, block, caps, palms)


def robot_frames(rig: Rig, robot, trace: EpisodeTrace, rows: np.ndarray) -> Iterator[np.ndarray]:
    """Rendered frames of a robot episode: state rows (T, n_state) drawn with the block."""
    for i, block in enumerate(trace.blocks):
        caps, palms = robot.primitives(rows[i])
        yield render_scene(rig, trace.scene, block, caps, palms)
