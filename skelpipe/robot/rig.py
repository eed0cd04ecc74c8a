"""A whole rig's kinematics: arm FK composed with the hand mount and the hand FK, batched.

``T_base_link = T_base_armroot @ T_armroot_flange(q_arm) @ T_flange_handroot @ T_handroot_link(q_hand)``
(composition at run time; arm and hand stay separate chains, so identical link names across
hands never clash).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..skeleton import NUM_HANDS, NUM_KEYPOINTS
from .embodiment import SIDES, Embodiment
from .keypoint_map import links_needed, map_keypoints
from .kinematics import KinematicChain, expand_couplings
from .urdf import hand_couplings


@dataclass
class RigPose:
    """FK result for B frames.

    keypoints_base: (B, 2, 21, 3) float64 metres in the rig base frame, NaN where missing.
    ee: side -> (B, 4, 4) ``T_base_ee`` of the action frame.
    hand_joints_all: side -> (B, n) radians, all hand URDF joints incl. coupled (``hand_joint_names``).
    """

    keypoints_base: np.ndarray
    ee: dict[str, np.ndarray]
    hand_joints_all: dict[str, np.ndarray]


class RigModel:
    """Maps ``observation.state`` rows (the embodiment's ``state_names`` order) to keypoints and
    end-effector poses."""

    def __init__(self, emb: Embodiment):
        self.emb = emb
        self.state_names = emb.state_names()
        self._arm: dict[str, tuple[KinematicChain, np.ndarray]] = {}
        self._hand: dict[str, tuple[KinematicChain, list, np.ndarray]] = {}
        self.hand_joint_names: dict[str, list[str]] = {}
        col = 0
        for side in emb.sides():
            arm = emb.arms[side]
            chain = KinematicChain.cached(arm.urdf, (arm.flange_link,), arm.root_link)
            # state columns of this arm, reordered to the chain's joint order
            cols = np.array([col + arm.joint_names.index(j) for j in chain.joint_names])
            self._arm[side] = (chain, cols)
            col += len(arm.joint_names)
            if side in emb.hands:
                hand = emb.hands[side]
                links = links_needed(hand.keypoints)
                if emb.actions.ee_frame not in ("hand_root", "flange"):
                    links.append(emb.actions.ee_frame)
                hchain = KinematicChain.cached(hand.urdf, tuple(links), hand.root_link)
                couplings = hand_couplings(hchain.facts, hand.couplings)
                hcols = np.arange(col, col + len(hand.joint_names))
                self._hand[side] = (hchain, couplings, hcols)
                self.hand_joint_names[side] = list(hchain.joint_names)
                col += len(hand.joint_names)

    def forward(self, state: np.ndarray) -> RigPose:
        """state: (B, n_state) radians -> :class:`RigPose`."""
        state = np.asarray(state, dtype=np.float64)
        B = state.shape[0]
        kp = np.full((B, NUM_HANDS, NUM_KEYPOINTS, 3), np.nan)
        ee: dict[str, np.ndarray] = {}
        hand_all: dict[str, np.ndarray] = {}
        ee_frame = self.emb.actions.ee_frame
        for side in self.emb.sides():
            arm_cfg = self.emb.arms[side]
            chain, cols = self._arm[side]
            T_flange = arm_cfg.base_pose @ chain.forward(state[:, cols])[arm_cfg.flange_link]  # (B, 4, 4)
            if side not in self._hand:
                ee[side] = T_flange
                continue
            hand_cfg = self.emb.hands[side]
            hchain, couplings, hcols = self._hand[side]
            q_all = expand_couplings(state[:, hcols], hand_cfg.joint_names, hchain.joint_names, couplings)
            hand_all[side] = q_all
            T_root = T_flange @ hand_cfg.mount  # (B, 4, 4) T_base_handroot
            links = hchain.forward(q_all)
            base_links = {name: T_root @ T for name, T in links.items()}
            kp[:, SIDES.index(side)] = map_keypoints(base_links, hand_cfg.keypoints)
            ee[side] = {"hand_root": T_root, "flange": T_flange}.get(ee_frame, base_links.get(ee_frame))
        return RigPose(kp, ee, hand_all)
