"""Batched inverse kinematics of one arm with joint limits (pytorch-kinematics' pseudo-inverse IK).

Targets are hand-root poses ``T_base_handroot`` (4, 4) in the rig base frame (metres); the arm's
flange target is ``inv(T_base_armroot) @ T_base_handroot @ inv(T_flange_handroot)``. Each solve is
warm-started from a seed configuration (the previous frame's, or FR3 home) plus a few random
restarts inside the limits; the best converged attempt wins. Unreachable targets are reported
(``reached`` False) with their remaining position / rotation error, never silently accepted.
"""

from __future__ import annotations

import contextlib
import io
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import torch

from ..robot.embodiment import ArmConfig, HandConfig
from ..robot.kinematics import quiet_parser
from ..robot.synth import FR3_HOME
from ..robot.urdf import urdf_facts

POS_TOL_M = 1e-3
ROT_TOL_RAD = np.radians(0.5)


@dataclass
class IKResult:
    """q: (B, 7) radians in the arm's ``joint_names`` order (the best attempt, also where not
    reached). pos_err_m, rot_err_rad: (B,) remaining errors. reached: (B,) bool within tolerance."""

    q: np.ndarray
    pos_err_m: np.ndarray
    rot_err_rad: np.ndarray
    reached: np.ndarray


def joint_limits(urdf, joint_names) -> np.ndarray:
    """(n, 2) lower/upper radians of ``joint_names`` from the URDF."""
    root = ET.parse(urdf).getroot()
    lim = {j.get("name"): j.find("limit") for j in root.findall("joint")}
    return np.array([[float(lim[n].get("lower")), float(lim[n].get("upper"))] for n in joint_names])


class ArmIK:
    """IK of one arm (+ its mounted hand's root frame) in the rig base frame."""

    def __init__(self, arm: ArmConfig, hand: HandConfig | None, retries: int = 4, seed: int = 0,
                 max_iterations: int = 200):
        import pytorch_kinematics as pk

        quiet_parser()
        facts = urdf_facts(arm.urdf)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            self.chain = pk.build_serial_chain_from_urdf(facts.xml, arm.flange_link).to(dtype=torch.float64)
        self.chain_joints = list(self.chain.get_joint_parameter_names())
        self.order = np.array([self.chain_joints.index(j) for j in arm.joint_names])  # chain col per config joint
        self.limits = joint_limits(arm.urdf, self.chain_joints)
        self.T_base_armroot = arm.base_pose
        self.mount_inv = np.linalg.inv(hand.mount) if hand is not None else np.eye(4)
        self.retries = retries
        self.max_iterations = max_iterations
        self.seed = seed
        self.home = FR3_HOME.copy()

    def flange_targets(self, T_base_handroot: np.ndarray) -> np.ndarray:
        """(B, 4, 4) hand-root targets -> (B, 4, 4) ``T_armroot_flange``."""
        return np.linalg.inv(self.T_base_armroot) @ np.asarray(T_base_handroot) @ self.mount_inv

    def forward(self, q: np.ndarray) -> np.ndarray:
        """(B, 7) config-order radians -> (B, 4, 4) ``T_base_handroot``."""
        qc = np.asarray(q, dtype=np.float64)[:, np.argsort(self.order)]
        with torch.no_grad():
            T = self.chain.forward_kinematics(torch.from_numpy(qc)).get_matrix().numpy()
        return self.T_base_armroot @ T @ np.linalg.inv(self.mount_inv)

    def solve(self, T_base_handroot: np.ndarray, q_seed: np.ndarray | None = None) -> IKResult:
        """Solve B targets (B, 4, 4); ``q_seed`` (B, 7) or (7,) config-order warm starts (default home)."""
        import pytorch_kinematics as pk

        targets = self.flange_targets(T_base_handroot)
        B = len(targets)
        seed = self.home if q_seed is None else np.asarray(q_seed, dtype=np.float64)
        seed = np.broadcast_to(seed, (B, 7))[:, np.argsort(self.order)]  # chain order
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        seed = np.clip(seed, lo + 1e-6, hi - 1e-6)
        rng = np.random.default_rng(self.seed)  # fresh per call: a solve is a pure function of its inputs
        starts = [seed]
        for _ in range(self.retries - 1):
            starts.append(np.clip(seed + rng.normal(0, 0.4, seed.shape), lo, hi))
        init = np.stack(starts, axis=1)  # (B, R, 7): per-problem warm starts
        with contextlib.redirect_stdout(io.StringIO()):
            ik = pk.PseudoInverseIK(self.chain, pos_tolerance=POS_TOL_M * 0.1, rot_tolerance=ROT_TOL_RAD * 0.1,
                                    retry_configs=torch.from_numpy(init[0]), joint_limits=torch.from_numpy(self.limits),
                                    max_iterations=self.max_iterations, early_stopping_any_converged=True,
                                    early_stopping_no_improvement=None, lr=0.5)
            ik.initial_config = torch.from_numpy(np.ascontiguousarray(init))  # pk reshapes (B, R, 7) itself
            sol = ik.solve(pk.Transform3d(matrix=torch.from_numpy(targets)))
        q_all = np.clip(sol.solutions.numpy(), lo, hi)  # (B, R, 7)
        T = self._fk_chain(q_all.reshape(-1, 7)).reshape(B, len(starts), 4, 4)
        pe, re = _pose_errors(T.reshape(-1, 4, 4), np.repeat(targets, len(starts), axis=0))
        pe, re = pe.reshape(B, -1), re.reshape(B, -1)
        # prefer reached, then close to the seed (smooth trajectories)
        cost = np.maximum(pe / POS_TOL_M, re / ROT_TOL_RAD).clip(min=0.5) + 0.01 * np.abs(q_all - seed[:, None]).sum(-1)
        best = np.argmin(cost, axis=1)
        rows = np.arange(B)
        pos_err, rot_err = pe[rows, best], re[rows, best]
        reached = (pos_err <= POS_TOL_M) & (rot_err <= ROT_TOL_RAD)
        return IKResult(q_all[rows, best][:, self.order], pos_err, rot_err, reached)

    def _fk_chain(self, q_chain: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.chain.forward_kinematics(torch.from_numpy(q_chain)).get_matrix().numpy()


def _pose_errors(T: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B,) position error metres and rotation error radians between (B, 4, 4) poses."""
    pe = np.linalg.norm(T[:, :3, 3] - target[:, :3, 3], axis=1)
    R = np.einsum("bji,bjk->bik", T[:, :3, :3], target[:, :3, :3])
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)
    return pe, np.arccos(cos)
