"""Scripted task-space trajectories (the oracle's plan and the demos' motion), pure numpy.

A plan is a sequence of control steps, each a hand pose ``T_base_hand`` (4, 4) and a closure
c in [0, 1]. Phases: approach (from the start pose to above the block), pre-grasp (down to
``PREGRASP_M`` above the grasp), grasp (down, then close to the contact closure), lift, and for
``pick_place`` move (above the pad), place (down until the block rests on the pad), release
(open) and retreat. Positions follow a minimum-jerk profile, rotations a slerp.

The grasp is planned in keypoints only: from the hand's keypoints at the contact closure the
hand-frame grasp frame is (origin: grasp centre, x: thumb -> fingers, z: wrist -> grasp centre);
it is placed on the block with x along one block face normal and z pointing down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from .hands import INDEX_TIP, MIDDLE_TIP, THUMB_TIP, contact_closure, grasp_centre
from .world import Box, Scene

PREGRASP_M = 0.10
LIFT_M = 0.12
#: seconds per phase
DURATIONS = {"approach": 1.2, "pregrasp": 0.8, "descend": 0.8, "close": 0.6, "lift": 0.8,
             "move": 1.2, "place": 0.8, "release": 0.5, "retreat": 0.6, "hold": 0.4}


@dataclass(frozen=True)
class Plan:
    """poses: (T, 4, 4) ``T_base_hand``; closure: (T,); phase: (T,) phase name of each step."""

    poses: np.ndarray
    closure: np.ndarray
    phase: tuple[str, ...]


def hand_grasp_frame(hand, c_contact: float) -> np.ndarray:
    """(4, 4) ``T_hand_grasp`` from the hand's keypoints at ``c_contact`` (see module docstring)."""
    kp = hand.keypoints(np.eye(4)[None], hand.closure_joints(np.array([c_contact])))[0]
    g = grasp_centre(kp)
    x = 0.5 * (kp[INDEX_TIP] + kp[MIDDLE_TIP]) - kp[THUMB_TIP]
    x /= np.linalg.norm(x)
    z = g - kp[0]
    z -= np.dot(z, x) * x
    z /= np.linalg.norm(z)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = g
    return T


def world_grasp_frame(centre, yaw: float, opposition_yaw: float) -> np.ndarray:
    """(4, 4) ``T_base_grasp`` at ``centre``: z down, x along the block face normal nearest to the
    preferred horizontal direction ``opposition_yaw`` (radians; the block is symmetric under 90 deg)."""
    rel = (yaw - opposition_yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4
    a = opposition_yaw + rel
    x = np.array([np.cos(a), np.sin(a), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = centre
    return T


def _min_jerk(n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n + 1)[1:]
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _segment(T0: np.ndarray, T1: np.ndarray, c0: float, c1: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    s = _min_jerk(n)
    rots = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))(s).as_matrix()
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, :3, :3] = rots
    T[:, :3, 3] = T0[:3, 3] + s[:, None] * (T1[:3, 3] - T0[:3, 3])
    return T, c0 + s * (c1 - c0)


class Planner:
    """Plans a task for one hand model. opposition_yaw: preferred thumb -> finger direction
    (radians about z); fps: control rate (steps/s)."""

    def __init__(self, hand, block_width_m: float, fps: int, opposition_yaw: float = np.pi / 2,
                 squeeze_m: float = 0.006):
        self.hand = hand
        self.fps = fps
        self.opposition_yaw = opposition_yaw
        self.c_contact = contact_closure(hand, block_width_m, squeeze_m)
        self.c_grip = min(1.0, self.c_contact + 0.03)
        self.T_hand_grasp = hand_grasp_frame(hand, self.c_contact)
        self.T_grasp_hand = np.linalg.inv(self.T_hand_grasp)

    def hand_pose_for(self, centre, yaw: float) -> np.ndarray:
        """``T_base_hand`` that puts the grasp frame on a block centre with the block's yaw."""
        return world_grasp_frame(centre, yaw, self.opposition_yaw) @ self.T_grasp_hand

    def start_pose(self, scene: Scene) -> np.ndarray:
        """A hand pose 25 cm above the table, nearer the robot than the block."""
        b = scene.block
        return self.hand_pose_for((b.centre[0] - 0.14, -0.35, 0.30), 0.0)

    def steps(self, phase: str) -> int:
        return max(2, int(round(DURATIONS[phase] * self.fps)))

    def plan(self, scene: Scene, start: np.ndarray | None = None, start_closure: float = 0.0) -> Plan:
        """The full scripted plan for ``scene`` from ``start`` (default :meth:`start_pose`)."""
        b: Box = scene.block
        up = np.array([0.0, 0.0, 1.0])
        grasp = self.hand_pose_for(b.centre, b.yaw)
        pre = grasp.copy()
        pre[:3, 3] += PREGRASP_M * up
        above = grasp.copy()
        above[:3, 3] += (PREGRASP_M + 0.05) * up
        lift = grasp.copy()
        lift[:3, 3] += LIFT_M * up
        T0 = self.start_pose(scene) if start is None else np.asarray(start)
        waypoints = [("approach", above, 0.0), ("pregrasp", pre, 0.0), ("descend", grasp, 0.0),
                     ("close", grasp, self.c_grip), ("lift", lift, self.c_grip)]
        if scene.task == "pick_place":
            p = scene.pad
            top = p.centre[2] + p.size[2] / 2 + b.size[2] / 2
            # keep the held block's yaw relative to the hand: place the grasp frame over the pad
            place = grasp.copy()
            place[:3, 3] += np.array([p.centre[0], p.centre[1], top]) - np.asarray(b.centre)
            over = place.copy()
            over[:3, 3] += LIFT_M * up
            retreat = place.copy()
            retreat[:3, 3] += PREGRASP_M * up
            waypoints += [("move", over, self.c_grip), ("place", place, self.c_grip),
                          ("release", place, 0.0), ("retreat", retreat, 0.0)]
        else:
            waypoints += [("hold", lift, self.c_grip)]
        poses, closure, phases = [], [], []
        T_prev, c_prev = T0, float(start_closure)
        for name, T, c in waypoints:
            n = self.steps(name)
            seg_T, seg_c = _segment(T_prev, T, c_prev, c, n)
            poses.append(seg_T)
            closure.append(seg_c)
            phases += [name] * n
            T_prev, c_prev = T, c
        return Plan(np.concatenate(poses), np.concatenate(closure), tuple(phases))
