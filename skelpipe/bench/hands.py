"""The two hands of the benchmark, behind one interface: 21 keypoints from a pose and a closure.

A hand model maps a hand-root pose ``T_base_hand`` (B, 4, 4) and joint values q (B, n) to the 21
skeleton keypoints (B, 21, 3) metres in the rig base frame. ``closure_joints(c)`` gives the joint
values of a natural grasp closure c in [0, 1] (0 open, 1 fully closed). The grasp predicate and
the scripted trajectories only use keypoints, so the robot hand and the human hand are
interchangeable in the simulator.

- :class:`RobotHand`: the embodiment's hand URDF (FK with couplings, the config's keypoint table).
- :class:`HumanHand`: the synthetic MANO-proportioned hand of ``skelpipe.human.synthetic`` with
  the fingers flexing and the thumb opposing as c rises; q = (c,).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..human.synthetic import make_hand
from ..robot.embodiment import HandConfig
from ..robot.keypoint_map import links_needed, map_keypoints
from ..robot.kinematics import KinematicChain, expand_couplings
from ..robot.urdf import hand_couplings

THUMB_TIP, INDEX_TIP, MIDDLE_TIP = 4, 8, 12

# closed-grasp joint values of the XHand1 topology (actuated order of fr3_xhand.yaml), radians
_XHAND_CLOSED = {"thumb_bend_joint": 0.0, "thumb_rota_joint1": 0.67, "thumb_rota_joint2": 1.6,
                 "index_bend_joint": 0.17, "index_joint1": 1.9, "index_joint2": 0.74,
                 "mid_joint1": 1.9, "mid_joint2": 0.69, "ring_joint1": 1.2, "ring_joint2": 1.1,
                 "pinky_joint1": 1.2, "pinky_joint2": 1.1}


def aperture(kp: np.ndarray) -> np.ndarray:
    """(..., 21, 3) -> (...,) metres between the thumb tip and the mean of index and middle tips."""
    fingers = 0.5 * (kp[..., INDEX_TIP, :] + kp[..., MIDDLE_TIP, :])
    return np.linalg.norm(kp[..., THUMB_TIP, :] - fingers, axis=-1)


def grasp_centre(kp: np.ndarray) -> np.ndarray:
    """(..., 21, 3) -> (..., 3): midpoint between the thumb tip and the index/middle tips."""
    fingers = 0.5 * (kp[..., INDEX_TIP, :] + kp[..., MIDDLE_TIP, :])
    return 0.5 * (kp[..., THUMB_TIP, :] + fingers)


class RobotHand:
    """A robot hand from its embodiment config. q: (B, n_actuated) radians (config order)."""

    kind = "robot"

    def __init__(self, cfg: HandConfig):
        self.cfg = cfg
        self.chain = KinematicChain(cfg.urdf, links_needed(cfg.keypoints), cfg.root_link)
        self.couplings = hand_couplings(self.chain.facts, cfg.couplings)
        self.joint_names = list(cfg.joint_names)
        closed = []
        for name in self.joint_names:
            key = next((k for k in _XHAND_CLOSED if name.endswith(k)), None)
            closed.append(_XHAND_CLOSED[key] if key else 0.8)
        self.q_closed = np.array(closed)

    def closure_joints(self, c: np.ndarray) -> np.ndarray:
        """(B,) closure -> (B, n) radians."""
        return np.asarray(c, dtype=np.float64)[:, None] * self.q_closed[None]

    def links_hand(self, q: np.ndarray) -> dict[str, np.ndarray]:
        q_all = expand_couplings(q, self.joint_names, self.chain.joint_names, self.couplings)
        return self.chain.forward(q_all)

    def keypoints(self, T_base_hand: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(B, 4, 4), (B, n) -> (B, 21, 3) metres, rig base frame."""
        links = {k: T_base_hand @ v for k, v in self.links_hand(np.asarray(q, dtype=np.float64)).items()}
        return map_keypoints(links, self.cfg.keypoints)


class HumanHand:
    """A right human hand of bone-chain length ``length_m`` (``skelpipe.skeleton.hand_length``).

    Hand frame (as ``make_hand``): wrist at the origin, fingers along -y, palm normal +z, fingers
    flex toward -z. q: (B, 1) closure in [0, 1].
    """

    kind = "human"
    joint_names = ["closure"]
    _FLEX = np.array([0.95, 0.8, 0.45])       # finger MCP / PIP / DIP flexion at c = 1, radians
    _THUMB_FLEX = np.array([0.1, 0.4, 0.35])  # thumb CMC / MCP / IP
    _OPPOSE = 1.35                            # thumb swing under the palm at c = 1, radians

    def __init__(self, length_m: float = 0.18):
        self.length_m = float(length_m)

    def closure_joints(self, c: np.ndarray) -> np.ndarray:
        return np.asarray(c, dtype=np.float64).reshape(-1, 1)

    def local(self, c: float) -> np.ndarray:
        """(21, 3) metres in the hand frame for closure c."""
        flex = np.zeros((5, 3))
        flex[1:] = self._FLEX * c
        flex[0] = self._THUMB_FLEX * c
        pts = make_hand(self.length_m, flex, np.zeros(5), right=True)
        axis = pts[5] - pts[1]
        axis /= np.linalg.norm(axis)
        pts[2:5] = Rotation.from_rotvec(-axis * self._OPPOSE * c).apply(pts[2:5] - pts[1]) + pts[1]
        return pts

    def keypoints(self, T_base_hand: np.ndarray, q: np.ndarray) -> np.ndarray:
        T = np.asarray(T_base_hand)
        local = np.stack([self.local(float(c)) for c in np.asarray(q).reshape(-1)])
        return np.einsum("bij,bkj->bki", T[:, :3, :3], local) + T[:, None, :3, 3]


def contact_closure(hand, width_m: float, squeeze_m: float = 0.006) -> float:
    """The closure at which the aperture equals ``width_m - squeeze_m`` (bisection; the hand
    squeezes slightly into the block, as a compliant grasp would). Raises ValueError if the hand
    cannot close that far."""
    target = width_m - squeeze_m
    eye = np.eye(4)[None]

    def ap(c: float) -> float:
        return float(aperture(hand.keypoints(eye, hand.closure_joints(np.array([c]))))[0])

    if ap(1.0) > target or ap(0.0) < target:
        raise ValueError(f"{hand.kind} hand aperture spans {ap(1.0):.3f}-{ap(0.0):.3f} m, block needs {target:.3f} m")
    lo, hi = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ap(mid) > target else (lo, mid)
    return 0.5 * (lo + hi)
