"""Batched forward kinematics of the embodiment URDFs.

FK runs in numpy (:mod:`.fk`), so the conversion path never imports torch (about 2.4 s and
180 MB per worker); its joint order and results are those of pytorch-kinematics, which the bench
keeps for IK (``tests/test_fk.py`` compares the two on every bundled URDF). ``<mimic>`` joints are
expanded here before FK (``q = multiplier * q_source + offset``). pytorch-kinematics' URDF parser
rejects old ``<transmission>`` tags and prints notes about unknown tags: transmissions are
stripped (:func:`.urdf.urdf_facts`), notes silenced (:func:`quiet_parser`). Chains are cached per
process (:func:`KinematicChain.cached`). All transforms are float64 ``T_a_b`` matrices (see
``skelpipe.camera``), metres.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import BadInput
from .fk import forward_tree, tree_joints
from .urdf import Coupling, urdf_facts


def quiet_parser() -> None:
    """Silence pytorch-kinematics' URDF parser notes (the bench's IK builds pk chains)."""
    from pytorch_kinematics.urdf_parser_py.xml_reflection import core

    core.on_error = lambda *a, **k: None


class KinematicChain:
    """One URDF as a batched FK function for a fixed set of links, relative to ``root_link``.

    joint_names: the order of the ``q`` columns (all movable URDF joints, in pytorch-kinematics'
    order: depth-first from the root, children in document order).
    """

    def __init__(self, urdf: Path, links: Sequence[str], root_link: str = ""):
        self.facts = urdf_facts(Path(urdf))
        self.root_link = root_link or self.facts.root_link
        self.links = list(dict.fromkeys(list(links) + [self.root_link]))
        missing = [l for l in self.links if l not in self.facts.links]
        if missing:
            raise BadInput(urdf, f"URDF has no link {missing[0]!r}")
        self._joints, self.joint_names = tree_joints(ET.fromstring(self.facts.xml), self.facts.root_link,
                                                     set(self.links))
        slot = {j.child: i for i, j in enumerate(self._joints)}
        self._slots = [slot.get(l, -1) for l in self.links]             # -1: the URDF root

    @staticmethod
    @lru_cache(maxsize=64)
    def cached(urdf: Path, links: tuple[str, ...], root_link: str = "") -> KinematicChain:
        """The chain for (urdf, links, root_link), built once per process (chains are immutable)."""
        return KinematicChain(urdf, links, root_link)

    def forward(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """q: (B, n_joints) radians in ``joint_names`` order -> link -> (B, 4, 4) ``T_root_link``."""
        q = np.asarray(q, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != len(self.joint_names):
            raise ValueError(f"expected (B, {len(self.joint_names)}) joints, got {q.shape}")
        if len(q) == 0:
            return {l: np.zeros((0, 4, 4)) for l in self.links}
        tree = forward_tree(self._joints, q)
        eye = np.broadcast_to(np.eye(4), (len(q), 4, 4))
        mats = {l: (eye if s < 0 else tree[s]) for l, s in zip(self.links, self._slots)}
        if self.root_link != self.facts.root_link:
            inv_root = np.linalg.inv(mats[self.root_link])
            mats = {l: inv_root @ m for l, m in mats.items()}
        return mats


def expand_couplings(q_actuated: np.ndarray, actuated: Sequence[str], all_joints: Sequence[str],
                     couplings: Sequence[Coupling]) -> np.ndarray:
    """(B, len(actuated)) -> (B, len(all_joints)): actuated values copied, coupled joints filled as
    ``multiplier * q[source] + offset``. Joints neither actuated nor coupled get NaN."""
    q_actuated = np.asarray(q_actuated, dtype=np.float64)
    out = np.full((q_actuated.shape[0], len(all_joints)), np.nan)
    col = {n: i for i, n in enumerate(all_joints)}
    for i, n in enumerate(actuated):
        out[:, col[n]] = q_actuated[:, i]
    pending = [c for c in couplings if c.joint in col and c.joint not in actuated]
    for _ in range(len(pending) + 1):  # chains of mimics resolve in a few sweeps
        for c in pending:
            out[:, col[c.joint]] = c.multiplier * out[:, col[c.source]] + c.offset
    return out


