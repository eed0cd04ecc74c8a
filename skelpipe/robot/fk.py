"""Batched forward kinematics of a URDF tree in numpy (pure array functions, no torch).

The URDF convention: ``T_child = T_parent @ origin(joint) @ motion(joint, q)``, where the origin is
``xyz`` (metres) and ``rpy`` (radians, ``R = Rz(yaw) Ry(pitch) Rx(roll)``) and the motion is a
rotation of ``q`` radians about the joint axis (revolute, continuous) or a translation of ``q``
metres along it (prismatic). Joint columns are ordered as pytorch-kinematics orders them
(depth-first from the root, children in document order), so ``q`` is interchangeable with a
``pk.build_chain_from_urdf`` chain; ``tests/test_fk.py`` checks both against each other.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

MOVABLE = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class TreeJoint:
    """One URDF joint. parent: index of the parent link's transform in the evaluation order (-1:
    the root); q_index: its column in ``q`` (-1: fixed); origin (4, 4); axis (3,) unit."""

    name: str
    kind: str
    child: str
    parent: int
    q_index: int
    origin: np.ndarray
    axis: np.ndarray


def _floats(text: str | None, default: tuple[float, ...]) -> np.ndarray:
    return np.array([float(x) for x in text.split()], float) if text else np.array(default, float)


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """(3,) roll, pitch, yaw radians -> (3, 3) ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def origin_matrix(element: ET.Element | None) -> np.ndarray:
    """A URDF ``<origin xyz rpy>`` element (or None: identity) -> (4, 4)."""
    out = np.eye(4)
    if element is not None:
        out[:3, :3] = rpy_matrix(_floats(element.get("rpy"), (0.0, 0.0, 0.0)))
        out[:3, 3] = _floats(element.get("xyz"), (0.0, 0.0, 0.0))
    return out


def axis_angle_matrices(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations about one unit axis (3,) by angles (B,) radians -> (B, 3, 3) (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def tree_joints(robot: ET.Element, root_link: str, needed: set[str]) -> tuple[list[TreeJoint], list[str]]:
    """The joints on the paths root -> each link in ``needed``, in evaluation order (parents
    first), and every movable joint name in pytorch-kinematics' column order."""
    children: dict[str, list[ET.Element]] = {}
    for j in robot.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)
    order: list[ET.Element] = []
    stack = list(reversed(children.get(root_link, [])))
    while stack:                                              # depth-first, document order
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children.get(j.find("child").get("link"), [])))
    names = [j.get("name") for j in order if j.get("type") in MOVABLE]
    parent_of = {j.find("child").get("link"): j for j in order}
    keep: set[str] = set()
    for link in needed:
        while link in parent_of and link not in keep:
            keep.add(link)
            link = parent_of[link].find("parent").get("link")
    slot = {root_link: -1}
    joints = []
    for j in order:
        child = j.find("child").get("link")
        if child not in keep:
            continue
        axis = _floats(j.find("axis").get("xyz") if j.find("axis") is not None else None, (1.0, 0.0, 0.0))
        kind = j.get("type")
        joints.append(TreeJoint(j.get("name"), kind, child, slot[j.find("parent").get("link")],
                                names.index(j.get("name")) if kind in MOVABLE else -1,
                                origin_matrix(j.find("origin")), axis / np.linalg.norm(axis)))
        slot[child] = len(joints) - 1
    return joints, names


def forward_tree(joints: list[TreeJoint], q: np.ndarray) -> np.ndarray:
    """q: (B, n) joint values (radians / metres) -> (J, B, 4, 4) ``T_root_child`` of each joint."""
    b = len(q)
    out = np.empty((len(joints), b, 4, 4))
    for i, j in enumerate(joints):
        local = np.broadcast_to(j.origin, (b, 4, 4)).copy()
        if j.kind in ("revolute", "continuous"):
            local[:, :3, :3] = j.origin[:3, :3] @ axis_angle_matrices(j.axis, q[:, j.q_index])
        elif j.kind == "prismatic":
            local[:, :3, 3] += (j.origin[:3, :3] @ j.axis)[None] * q[:, j.q_index, None]
        out[i] = local if j.parent < 0 else out[j.parent] @ local
    return out


__all__ = ["TreeJoint", "tree_joints", "forward_tree", "rpy_matrix", "origin_matrix", "axis_angle_matrices"]
