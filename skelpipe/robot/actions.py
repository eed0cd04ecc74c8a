"""Action vectors from end-effector poses and joint angles (pure functions).

ee_pose layout, per side: ``[x, y, z]`` (metres, rig base frame), the 6-D rotation = the first two
columns of R (``r11 r21 r31 r12 r22 r32``), then the hand's actuated joints (radians). For FR3
with XHand1 this is 2 x (3 + 6 + 12) = 42. joints layout, per side: the arm joints then all hand
URDF joints including coupled ones (FR3 + Inspire: 2 x (7 + 12) = 38).
"""

from __future__ import annotations

import numpy as np

from ..rotation6d import ROT6D_NAMES, rotation_6d
from .embodiment import Embodiment


def action_names(emb: Embodiment, hand_joint_names: dict[str, list[str]]) -> list[str]:
    """Names of the action vector elements, e.g. ``left.ee.x`` ... ``right.right_hand_mid_joint2``."""
    names: list[str] = []
    for side in emb.sides():
        if emb.actions.layout == "ee_pose":
            names += [f"{side}.ee.{c}" for c in ("x", "y", "z")] + [f"{side}.ee.{c}" for c in ROT6D_NAMES]
            if side in emb.hands:
                names += [f"{side}.{j}" for j in emb.hands[side].joint_names]
        else:
            names += [f"{side}.{j}" for j in emb.arms[side].joint_names]
            names += [f"{side}.{j}" for j in hand_joint_names.get(side, [])]
    return names


def build_actions(emb: Embodiment, state: np.ndarray, ee: dict[str, np.ndarray],
                  hand_joints_all: dict[str, np.ndarray]) -> np.ndarray:
    """Assemble (B, D) float32 actions from the state (B, n_state) that defines them, its
    end-effector poses (side -> (B, 4, 4)) and expanded hand joints (side -> (B, n))."""
    parts = []
    col = 0
    for side in emb.sides():
        n_arm = len(emb.arms[side].joint_names)
        n_hand = len(emb.hands[side].joint_names) if side in emb.hands else 0
        if emb.actions.layout == "ee_pose":
            T = ee[side]
            parts += [T[:, :3, 3], rotation_6d(T[:, :3, :3])]
            if n_hand:
                parts.append(state[:, col + n_arm: col + n_arm + n_hand])
        else:
            parts.append(state[:, col: col + n_arm])
            if side in hand_joints_all:
                parts.append(hand_joints_all[side])
        col += n_arm + n_hand
    return np.concatenate(parts, axis=1).astype(np.float32)
