"""The robot in the world: an embodiment whose ``acting`` arm follows hand-root poses through IK
while the other arm (if any) stays at FR3 home with an open hand.

State rows are the embodiment's ``observation.state`` order (per side: arm joints then actuated
hand joints, radians), so they can be written as recorded joint states and read back by
``skelpipe ingest-robot``.
"""

from __future__ import annotations

import numpy as np

from ..robot.embodiment import Embodiment
from ..robot.kinematics import KinematicChain
from ..robot.synth import FR3_HOME
from .hands import RobotHand
from .ik import ArmIK, IKResult
from .render import robot_primitives


class WorldRobot:
    """FK / IK / drawing of a bimanual (or single-arm) embodiment with one acting side."""

    def __init__(self, emb: Embodiment, acting: str = "right", ik_seed: int = 0):
        if acting not in emb.arms or acting not in emb.hands:
            raise ValueError(f"embodiment {emb.name} has no {acting} arm with a hand")
        self.emb = emb
        self.acting = acting
        self.hands = {s: RobotHand(emb.hands[s]) for s in emb.sides() if s in emb.hands}
        self.hand = self.hands[acting]
        self.ik = ArmIK(emb.arms[acting], emb.hands[acting], seed=ik_seed)
        self._links = {}
        for s in emb.sides():
            arm = emb.arms[s]
            names = [f"fr3_link{i}" for i in range(9)]
            chain = KinematicChain(arm.urdf, names, arm.root_link)
            self._links[s] = (chain, names, np.array([chain.joint_names.index(j) for j in arm.joint_names]))
        # column ranges of each side in the state row
        self.cols: dict[str, tuple[slice, slice | None]] = {}
        col = 0
        for s in emb.sides():
            n_arm = len(emb.arms[s].joint_names)
            n_hand = len(emb.hands[s].joint_names) if s in emb.hands else 0
            self.cols[s] = (slice(col, col + n_arm), slice(col + n_arm, col + n_arm + n_hand) if n_hand else None)
            col += n_arm + n_hand
        self.n_state = col

    def home_state(self) -> np.ndarray:
        """(n_state,) every arm at FR3 home, hands open."""
        row = np.zeros(self.n_state)
        for s, (arm, _) in self.cols.items():
            row[arm] = FR3_HOME
        return row

    def states_for(self, hand_poses: np.ndarray, q_hand: np.ndarray, q_seed: np.ndarray | None = None) -> tuple[np.ndarray, IKResult]:
        """(T, 4, 4) acting hand poses and (T, n_hand) joints -> (T, n_state) state rows by IK,
        warm-started frame by frame from ``q_seed`` (7,) (default home) along the trajectory."""
        T = len(hand_poses)
        rows = np.repeat(self.home_state()[None], T, axis=0)
        arm_cols, hand_cols = self.cols[self.acting]
        seed = FR3_HOME if q_seed is None else np.asarray(q_seed)
        # one batched solve from the seed, then a second pass seeded by each neighbour's solution
        first = self.ik.solve(hand_poses, seed)
        prev = np.vstack([seed[None], first.q[:-1]])
        second = self.ik.solve(hand_poses, prev)
        better = (second.pos_err_m + second.rot_err_rad * 0.1) < (first.pos_err_m + first.rot_err_rad * 0.1)
        res = IKResult(np.where(better[:, None], second.q, first.q), np.where(better, second.pos_err_m, first.pos_err_m),
                       np.where(better, second.rot_err_rad, first.rot_err_rad), np.where(better, second.reached, first.reached))
        rows[:, arm_cols] = res.q
        rows[:, hand_cols] = q_hand
        return rows, res

    def acting_pose(self, rows: np.ndarray) -> np.ndarray:
        """(T, n_state) -> (T, 4, 4) acting hand-root poses by FK."""
        return self.ik.forward(rows[:, self.cols[self.acting][0]])

    def primitives(self, row: np.ndarray):
        """Capsules and palm polygons of the whole robot for one state row."""
        caps, palms = [], []
        for s, (arm_cols, hand_cols) in self.cols.items():
            chain, names, order = self._links[s]
            q = np.empty((1, len(order)))
            q[0, order] = row[arm_cols]
            links = chain.forward(q)
            base = self.emb.arms[s].base_pose
            pts = [(base @ links[n][0])[:3, 3] for n in names]
            kp = np.full((21, 3), np.nan)
            if hand_cols is not None:
                T_hand = base @ links[names[-1]][0] @ self.emb.hands[s].mount
                kp = self.hands[s].keypoints(T_hand[None], row[hand_cols][None])[0]
            c, p = robot_primitives(pts, kp)
            caps += c
            palms += p
        return caps, palms
