"""What a URDF declares (links, movable joints, ``<mimic>`` couplings, the root) and the
embodiment config's checks against it. Transmissions are stripped on reading (old
``<transmission>`` tags that pytorch-kinematics' parser rejects)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import BadInput
from ..skeleton import KEYPOINT_NAMES

if TYPE_CHECKING:
    from .embodiment import Embodiment


@dataclass(frozen=True)
class Coupling:
    """A coupled (mimic) joint: ``q[joint] = multiplier * q[source] + offset`` (radians)."""

    joint: str
    source: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class UrdfFacts:
    """What the config validation needs from a URDF: links, movable joints, mimic couplings, root."""

    path: Path
    root_link: str
    links: frozenset[str]
    movable_joints: tuple[str, ...]
    mimic: tuple[Coupling, ...]
    xml: bytes


@lru_cache(maxsize=64)
def urdf_facts(path: Path) -> UrdfFacts:
    """Parse a URDF file (transmissions stripped). Raises BadInput if it is not a URDF."""
    try:
        root = ET.fromstring(Path(path).read_bytes())
    except (ET.ParseError, OSError) as exc:
        raise BadInput(path, f"not a readable URDF ({exc})") from None
    if root.tag != "robot":
        raise BadInput(path, "not a URDF (top element is not <robot>)")
    for t in root.findall("transmission"):
        root.remove(t)
    links = frozenset(l.get("name") for l in root.findall("link"))
    children = {j.find("child").get("link") for j in root.findall("joint") if j.find("child") is not None}
    roots = sorted(links - children)
    if len(roots) != 1:
        raise BadInput(path, f"URDF must have exactly one root link, found {roots}")
    movable, mimic = [], []
    for j in root.findall("joint"):
        if j.get("type") in ("revolute", "continuous", "prismatic"):
            movable.append(j.get("name"))
            m = j.find("mimic")
            if m is not None:
                mimic.append(Coupling(j.get("name"), m.get("joint"), float(m.get("multiplier", 1.0)),
                                      float(m.get("offset", 0.0))))
    return UrdfFacts(Path(path), roots[0], links, tuple(movable), tuple(mimic), ET.tostring(root))


def hand_couplings(facts: UrdfFacts, extra: Sequence[Coupling]) -> list[Coupling]:
    """URDF mimic couplings, overridden/extended by the config's ``coupled`` entries."""
    by_joint = {c.joint: c for c in facts.mimic}
    by_joint.update({c.joint: c for c in extra})
    return list(by_joint.values())


def validate_embodiment_urdfs(emb: Embodiment, fail: Callable[[str, str], Exception]) -> None:
    """Check every joint and link the config names against its URDF; raise ``fail(key, problem)``."""
    for side, arm in emb.arms.items():
        facts = urdf_facts(arm.urdf)
        for i, j in enumerate(arm.joint_names):
            if j not in facts.movable_joints:
                raise fail(f"arms.{side}.joint_names[{i}]", f"{j!r} is not a movable joint of {arm.urdf.name}")
        missing = [j for j in facts.movable_joints if j not in arm.joint_names]
        if missing:
            raise fail(f"arms.{side}.joint_names", f"{arm.urdf.name} joint {missing[0]!r} is not listed")
        for key, link in (("flange_link", arm.flange_link), ("root_link", arm.root_link)):
            if link and link not in facts.links:
                raise fail(f"arms.{side}.{key}", f"{arm.urdf.name} has no link {link!r}")
    for side, hand in emb.hands.items():
        facts = urdf_facts(hand.urdf)
        if hand.root_link not in facts.links:
            raise fail(f"hands.{side}.root_link", f"{hand.urdf.name} has no link {hand.root_link!r}")
        couplings = hand_couplings(facts, hand.couplings)
        coupled = {c.joint for c in couplings}
        for i, j in enumerate(hand.joint_names):
            if j not in facts.movable_joints:
                raise fail(f"hands.{side}.joint_names[{i}]", f"{j!r} is not a movable joint of {hand.urdf.name}")
            if j in coupled:
                raise fail(f"hands.{side}.joint_names[{i}]", f"{j!r} is a coupled (mimic) joint; list its source")
        for c in couplings:
            if c.source not in facts.movable_joints:
                raise fail(f"hands.{side}.coupled.{c.joint}", f"source {c.source!r} is not a joint")
        uncovered = [j for j in facts.movable_joints if j not in hand.joint_names and j not in coupled]
        if uncovered:
            raise fail(f"hands.{side}.joint_names", f"{hand.urdf.name} joint {uncovered[0]!r} is neither listed nor coupled")
        for name, src in zip(KEYPOINT_NAMES, hand.keypoints):
            for link in (src.link, src.link_b):
                if link and link not in facts.links:
                    raise fail(f"hands.{side}.keypoints.{name}", f"{hand.urdf.name} has no link {link!r}")
        ee = emb.actions.ee_frame
        if ee not in ("hand_root", "flange") and ee not in facts.links:
            raise fail("actions.ee_frame", f"{hand.urdf.name} has no link {ee!r}")
    if emb.actions.ee_frame not in ("hand_root", "flange") and not emb.hands:
        raise fail("actions.ee_frame", "a hand link needs hands")
