"""The embodiment config: which URDFs, joints, topics, camera and action layout a robot rig has.

A YAML file (bundled ones live in ``skelpipe/embodiments/``), validated on load: every error is a
:class:`BadConfig` naming the dotted key (``hands.left.keypoints.thumb_ip: unknown link``).
The format is documented in ``docs/embodiment.md``. Relative URDF/calibration paths resolve
against the config file's folder, then against each folder of ``$SKELPIPE_URDF_PATH``.
"""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from ..camera import make_transform, quat_to_matrix, rpy_to_matrix
from ..errors import BadConfig
from ..skeleton import HANDS, KEYPOINT_NAMES

BUNDLED_DIR = Path(__file__).resolve().parents[1] / "embodiments"
URDF_PATH_ENV = "SKELPIPE_URDF_PATH"
SIDES = HANDS  # ("left", "right")

#: Quality code of each mapped keypoint (stored as strings in the episode metadata).
QUALITY_PHYSICAL, QUALITY_INTERPOLATED, QUALITY_MISSING = "physical", "interpolated", "missing"


@dataclass(frozen=True)
class KeypointSource:
    """Where one of the 21 keypoints comes from, in the hand URDF.

    kind "link": origin of ``link`` plus ``offset`` (metres, in the link frame).
    kind "lerp": the point at ``fraction`` of the way from ``link``'s origin to ``link_b``'s.
    kind "missing": the hand has no such point (written invalid, never invented).
    """

    kind: str
    link: str = ""
    link_b: str = ""
    fraction: float = 0.0
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def quality(self) -> str:
        return {"link": QUALITY_PHYSICAL, "lerp": QUALITY_INTERPOLATED, "missing": QUALITY_MISSING}[self.kind]


@dataclass(frozen=True)
class Coupling:
    """A coupled (mimic) joint: ``q[joint] = multiplier * q[source] + offset`` (radians)."""

    joint: str
    source: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class ArmConfig:
    """One arm. base_pose: (4, 4) ``T_base_armroot`` (metres). joint_names: URDF joint names, the
    state order; the recording publishes them as ``recorded_prefix + name``."""

    urdf: Path
    flange_link: str
    joint_names: tuple[str, ...]
    base_pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    root_link: str = ""
    recorded_prefix: str = ""

    def recorded_names(self) -> tuple[str, ...]:
        return tuple(self.recorded_prefix + n for n in self.joint_names)


@dataclass(frozen=True)
class HandConfig:
    """One hand, mounted on the arm flange of the same side by ``mount`` = (4, 4) ``T_flange_handroot``.

    joint_names: the actuated (recorded) URDF joints; coupled joints are filled in before FK.
    keypoints: 21 :class:`KeypointSource` in skeleton order.
    """

    urdf: Path
    root_link: str
    joint_names: tuple[str, ...]
    keypoints: tuple[KeypointSource, ...]
    mount: np.ndarray = field(default_factory=lambda: np.eye(4))
    couplings: tuple[Coupling, ...] = ()
    recorded_prefix: str = ""

    def recorded_names(self) -> tuple[str, ...]:
        return tuple(self.recorded_prefix + n for n in self.joint_names)

    def quality(self) -> list[str]:
        return [k.quality for k in self.keypoints]


@dataclass(frozen=True)
class CameraConfig:
    """Camera topics, intrinsics source and extrinsics ``T_base_camera`` (optical frame).

    intrinsics_file: None = read the CameraInfo topic. extrinsics: a fixed (4, 4) matrix, or
    ``extrinsics_tf`` = (parent_frame, child_frame) looked up in TF at every frame.
    resize: None or (width, height, mode) with mode "stretch" (keeps u, v) or "crop" (centre crop
    to the target aspect first; u, v are remapped).
    """

    image_topic: str
    info_topic: str | None = None
    intrinsics_file: Path | None = None
    extrinsics: np.ndarray | None = None
    extrinsics_tf: tuple[str, str] | None = None
    resize: tuple[int, int, str] | None = None


@dataclass(frozen=True)
class ActionConfig:
    """How the action vector is defined.

    layout "ee_pose": per side [ee position (3, metres), 6-D rotation (first two columns of R, 6),
    hand joints (actuated, radians)]. layout "joints": per side [arm joints, all hand joints
    including coupled ones]. source "observed": the synchronised state ``horizon`` frames later;
    "command": the latest command <= the frame time on ``command_topics`` (within ``max_age_s``).
    ee_frame: "hand_root", "flange" or a hand link name.
    """

    layout: str = "ee_pose"
    source: str = "observed"
    horizon: int = 1
    ee_frame: str = "hand_root"
    command_topics: tuple[str, ...] = ()
    max_age_s: float = 0.05


@dataclass(frozen=True)
class SyncConfig:
    """max_gap_periods: a joint sample bracket wider than this many nominal periods drops the frame.
    clock: "auto" (header stamps unless they disagree with log time by > clock_tolerance_s),
    "header" or "log"."""

    max_gap_periods: float = 3.0
    clock: str = "auto"
    clock_tolerance_s: float = 1.0


@dataclass(frozen=True)
class Embodiment:
    """A whole rig. arms/hands: side -> config (a side may be absent: its keypoints are invalid)."""

    name: str
    robot_type: str
    path: Path
    base_frame: str
    arms: Mapping[str, ArmConfig]
    hands: Mapping[str, HandConfig]
    camera: CameraConfig
    joint_state_topics: tuple[str, ...]
    tf_topics: tuple[str, ...] = ("/tf",)
    tf_static_topics: tuple[str, ...] = ("/tf_static",)
    actions: ActionConfig = ActionConfig()
    sync: SyncConfig = SyncConfig()
    raw: Mapping[str, Any] = field(default_factory=dict)

    def sides(self) -> list[str]:
        return [s for s in SIDES if s in self.arms]

    def state_names(self) -> list[str]:
        """Names of ``observation.state``: per side the arm then the hand joints (as recorded)."""
        names: list[str] = []
        for side in self.sides():
            names += [f"{side}.{n}" for n in self.arms[side].joint_names]
            if side in self.hands:
                names += [f"{side}.{n}" for n in self.hands[side].joint_names]
        return names

    def recorded_joint_names(self) -> list[str]:
        """The recorded joint names, in ``observation.state`` order."""
        names: list[str] = []
        for side in self.sides():
            names += self.arms[side].recorded_names()
            if side in self.hands:
                names += self.hands[side].recorded_names()
        return names


# ---- loading -------------------------------------------------------------------------------

def bundled_names() -> list[str]:
    return sorted(p.stem for p in BUNDLED_DIR.glob("*.yaml"))


def resolve_embodiment_path(name_or_path: str | Path) -> Path:
    """A bundled name (``fr3_xhand``) or a path to a YAML file."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise BadConfig(p, "embodiment config not found")
        return p
    bundled = BUNDLED_DIR / f"{name_or_path}.yaml"
    if bundled.is_file():
        return bundled
    raise BadConfig(None, f"embodiment: {name_or_path!r} is neither a file nor a bundled config "
                          f"({', '.join(bundled_names())})")


def load_embodiment(name_or_path: str | Path, overrides: Mapping[str, Any] | None = None) -> Embodiment:
    """Load and validate an embodiment config. ``overrides``: dotted key -> value, applied first
    (e.g. ``{"hands.right.urdf": "/opt/xhand/xhand_right.urdf"}``)."""
    path = resolve_embodiment_path(name_or_path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise BadConfig(path, f"not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(raw, dict):
        raise BadConfig(path, "the embodiment config must be a mapping")
    for key, value in (overrides or {}).items():
        _set_dotted(raw, key, value)
    return _Parser(path).embodiment(raw)


def _set_dotted(obj: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    for p in parts[:-1]:
        obj = obj.setdefault(p, {})
    obj[parts[-1]] = value


class _Parser:
    """Strict section-by-section validation; every error names the dotted key."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, problem: str) -> BadConfig:
        return BadConfig(self.path, f"{key}: {problem}")

    def section(self, obj: Any, key: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
        if not isinstance(obj, Mapping):
            raise self.fail(key, "must be a mapping")
        for k in obj:
            if k not in allowed:
                close = difflib.get_close_matches(str(k), sorted(allowed), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else f" (allowed: {', '.join(sorted(allowed))})"
                raise self.fail(f"{key}.{k}" if key else str(k), f"unknown key{hint}")
        for k in required:
            if k not in obj:
                raise self.fail(f"{key}.{k}" if key else k, "missing required key")
        return dict(obj)

    def string(self, obj: Any, key: str) -> str:
        if not isinstance(obj, str) or not obj:
            raise self.fail(key, "must be a non-empty string")
        return obj

    def strings(self, obj: Any, key: str) -> tuple[str, ...]:
        if isinstance(obj, str):
            obj = [obj]
        if not isinstance(obj, list) or not all(isinstance(x, str) and x for x in obj):
            raise self.fail(key, "must be a list of strings")
        return tuple(obj)

    def number(self, obj: Any, key: str, lo: float | None = None) -> float:
        if isinstance(obj, bool) or not isinstance(obj, (int, float)) or not np.isfinite(obj):
            raise self.fail(key, "must be a number")
        if lo is not None and obj < lo:
            raise self.fail(key, f"must be >= {lo}")
        return float(obj)

    def vector(self, obj: Any, key: str, n: int) -> tuple[float, ...]:
        if not isinstance(obj, list) or len(obj) != n:
            raise self.fail(key, f"must be a list of {n} numbers")
        return tuple(self.number(x, f"{key}[{i}]") for i, x in enumerate(obj))

    def pose(self, obj: Any, key: str) -> np.ndarray:
        """{xyz: [3], rpy: [3]} or {xyz, quat_xyzw: [4]} or {matrix: 4x4} -> (4, 4)."""
        sec = self.section(obj, key, {"xyz", "rpy", "quat_xyzw", "matrix"})
        if "matrix" in sec:
            m = sec["matrix"]
            if not isinstance(m, list) or len(m) != 4:
                raise self.fail(f"{key}.matrix", "must be 4 rows of 4 numbers")
            T = np.array([self.vector(r, f"{key}.matrix[{i}]", 4) for i, r in enumerate(m)])
            if not np.allclose(T[3], [0, 0, 0, 1]):
                raise self.fail(f"{key}.matrix", "last row must be 0 0 0 1")
            return T
        xyz = self.vector(sec.get("xyz", [0, 0, 0]), f"{key}.xyz", 3)
        if "quat_xyzw" in sec:
            R = quat_to_matrix(self.vector(sec["quat_xyzw"], f"{key}.quat_xyzw", 4))
        else:
            R = rpy_to_matrix(self.vector(sec.get("rpy", [0, 0, 0]), f"{key}.rpy", 3))
        return make_transform(R, xyz)

    def file(self, obj: Any, key: str) -> Path:
        rel = Path(os.path.expandvars(os.path.expanduser(self.string(obj, key))))
        candidates = [rel] if rel.is_absolute() else [self.path.parent / rel] + [
            Path(d) / rel for d in os.environ.get(URDF_PATH_ENV, "").split(os.pathsep) if d]
        for c in candidates:
            if c.is_file():
                return c.resolve()
        where = ", ".join(str(c) for c in candidates)
        raise self.fail(key, f"file not found (looked in {where}; set ${URDF_PATH_ENV} or override the key)")

    # ---- sections ----------------------------------------------------------------------------
    def embodiment(self, raw: dict) -> Embodiment:
        top = self.section(raw, "", {"name", "robot_type", "base_frame", "arms", "hands", "camera",
                                     "joint_state_topics", "tf_topics", "tf_static_topics", "actions",
                                     "sync", "description"},
                           {"name", "arms", "camera", "joint_state_topics"})
        arms_raw = self.section(top["arms"], "arms", set(SIDES))
        if not arms_raw:
            raise self.fail("arms", "at least one of left/right is required")
        arms = {s: self.arm(v, f"arms.{s}") for s, v in arms_raw.items()}
        hands_raw = self.section(top.get("hands", {}), "hands", set(SIDES))
        hands = {}
        for s, v in hands_raw.items():
            if s not in arms:
                raise self.fail(f"hands.{s}", f"a hand needs an arm on the same side (arms.{s})")
            hands[s] = self.hand(v, f"hands.{s}")
        emb = Embodiment(
            name=self.string(top["name"], "name"),
            robot_type=self.string(top.get("robot_type", top["name"]), "robot_type"),
            path=self.path,
            base_frame=self.string(top.get("base_frame", "base"), "base_frame"),
            arms=arms, hands=hands,
            camera=self.camera(top["camera"], "camera"),
            joint_state_topics=self.strings(top["joint_state_topics"], "joint_state_topics"),
            tf_topics=self.strings(top.get("tf_topics", ["/tf"]), "tf_topics"),
            tf_static_topics=self.strings(top.get("tf_static_topics", ["/tf_static"]), "tf_static_topics"),
            actions=self.actions(top.get("actions", {}), "actions"),
            sync=self.sync(top.get("sync", {}), "sync"),
            raw=raw,
        )
        if emb.actions.source == "command" and not emb.actions.command_topics:
            raise self.fail("actions.command_topics", "required when actions.source is 'command'")
        from .kinematics import validate_embodiment_urdfs  # URDF-dependent checks

        validate_embodiment_urdfs(emb, self.fail)
        return emb

    def arm(self, obj: Any, key: str) -> ArmConfig:
        sec = self.section(obj, key, {"urdf", "flange_link", "joint_names", "base_pose", "root_link",
                                      "recorded_prefix"}, {"urdf", "flange_link", "joint_names"})
        return ArmConfig(
            urdf=self.file(sec["urdf"], f"{key}.urdf"),
            flange_link=self.string(sec["flange_link"], f"{key}.flange_link"),
            joint_names=self.strings(sec["joint_names"], f"{key}.joint_names"),
            base_pose=self.pose(sec.get("base_pose", {}), f"{key}.base_pose"),
            root_link=str(sec.get("root_link", "") or ""),
            recorded_prefix=str(sec.get("recorded_prefix", "") or ""),
        )

    def hand(self, obj: Any, key: str) -> HandConfig:
        sec = self.section(obj, key, {"urdf", "root_link", "mount", "joint_names", "coupled",
                                      "keypoints", "recorded_prefix"},
                           {"urdf", "root_link", "joint_names", "keypoints"})
        couplings = []
        coupled = self.section(sec.get("coupled", {}), f"{key}.coupled", set(sec.get("coupled", {}) or {}))
        for joint, spec in coupled.items():
            ck = f"{key}.coupled.{joint}"
            c = self.section(spec, ck, {"source", "multiplier", "offset"}, {"source"})
            couplings.append(Coupling(joint, self.string(c["source"], f"{ck}.source"),
                                      self.number(c.get("multiplier", 1.0), f"{ck}.multiplier"),
                                      self.number(c.get("offset", 0.0), f"{ck}.offset")))
        kp = self.section(sec["keypoints"], f"{key}.keypoints", set(KEYPOINT_NAMES), set(KEYPOINT_NAMES))
        sources = tuple(self.keypoint(kp[n], f"{key}.keypoints.{n}") for n in KEYPOINT_NAMES)
        return HandConfig(
            urdf=self.file(sec["urdf"], f"{key}.urdf"),
            root_link=self.string(sec["root_link"], f"{key}.root_link"),
            joint_names=self.strings(sec["joint_names"], f"{key}.joint_names"),
            keypoints=sources,
            mount=self.pose(sec.get("mount", {}), f"{key}.mount"),
            couplings=tuple(couplings),
            recorded_prefix=str(sec.get("recorded_prefix", "") or ""),
        )

    def keypoint(self, obj: Any, key: str) -> KeypointSource:
        if obj is None or obj == "missing":
            return KeypointSource("missing")
        if isinstance(obj, str):
            return KeypointSource("link", link=obj)
        sec = self.section(obj, key, {"link", "offset", "lerp", "fraction"})
        if "lerp" in sec:
            pair = self.strings(sec["lerp"], f"{key}.lerp")
            if len(pair) != 2:
                raise self.fail(f"{key}.lerp", "must name two links [from, to]")
            f = self.number(sec.get("fraction", 0.5), f"{key}.fraction")
            if not 0.0 <= f <= 1.0:
                raise self.fail(f"{key}.fraction", "must be within [0, 1]")
            if "link" in sec or "offset" in sec:
                raise self.fail(key, "use either lerp (+ fraction) or link (+ offset), not both")
            return KeypointSource("lerp", link=pair[0], link_b=pair[1], fraction=f)
        if "link" not in sec:
            raise self.fail(key, "needs 'link' or 'lerp' (or the string 'missing')")
        offset = self.vector(sec.get("offset", [0, 0, 0]), f"{key}.offset", 3)
        return KeypointSource("link", link=self.string(sec["link"], f"{key}.link"), offset=offset)

    def camera(self, obj: Any, key: str) -> CameraConfig:
        sec = self.section(obj, key, {"image_topic", "info_topic", "intrinsics_file", "extrinsics", "resize"},
                           {"image_topic", "extrinsics"})
        sec = {k: v for k, v in sec.items() if v is not None}  # `null` (e.g. from --set) = absent
        if ("info_topic" in sec) == ("intrinsics_file" in sec):
            raise self.fail(f"{key}.info_topic", "give exactly one of info_topic or intrinsics_file")
        ext = sec["extrinsics"]
        matrix, tf_pair = None, None
        if isinstance(ext, Mapping) and "tf" in ext:
            e = self.section(ext, f"{key}.extrinsics", {"tf"})
            t = self.section(e["tf"], f"{key}.extrinsics.tf", {"parent", "child"}, {"parent", "child"})
            tf_pair = (self.string(t["parent"], f"{key}.extrinsics.tf.parent"),
                       self.string(t["child"], f"{key}.extrinsics.tf.child"))
        elif isinstance(ext, Mapping) and "file" in ext:
            e = self.section(ext, f"{key}.extrinsics", {"file"})
            fpath = self.file(e["file"], f"{key}.extrinsics.file")
            from ..camera import load_transform

            matrix = load_transform(fpath)
        else:
            matrix = self.pose(ext, f"{key}.extrinsics")
        resize = None
        if sec.get("resize") is not None:
            r = self.section(sec["resize"], f"{key}.resize", {"width", "height", "mode"}, {"width", "height"})
            w = int(self.number(r["width"], f"{key}.resize.width", 2))
            h = int(self.number(r["height"], f"{key}.resize.height", 2))
            if w % 2 or h % 2:
                raise self.fail(f"{key}.resize", "width and height must be even (yuv420p video)")
            mode = r.get("mode", "stretch")
            if mode not in ("stretch", "crop"):
                raise self.fail(f"{key}.resize.mode", "must be 'stretch' or 'crop'")
            resize = (w, h, mode)
        return CameraConfig(
            image_topic=self.string(sec["image_topic"], f"{key}.image_topic"),
            info_topic=self.string(sec["info_topic"], f"{key}.info_topic") if "info_topic" in sec else None,
            intrinsics_file=self.file(sec["intrinsics_file"], f"{key}.intrinsics_file")
            if "intrinsics_file" in sec else None,
            extrinsics=matrix, extrinsics_tf=tf_pair, resize=resize,
        )

    def actions(self, obj: Any, key: str) -> ActionConfig:
        sec = self.section(obj, key, {"layout", "source", "horizon", "ee_frame", "command_topics", "max_age_s"})
        a = ActionConfig(
            layout=str(sec.get("layout", "ee_pose")),
            source=str(sec.get("source", "observed")),
            horizon=int(self.number(sec.get("horizon", 1), f"{key}.horizon", 1)),
            ee_frame=self.string(sec.get("ee_frame", "hand_root"), f"{key}.ee_frame"),
            command_topics=self.strings(sec.get("command_topics", []), f"{key}.command_topics")
            if sec.get("command_topics") else (),
            max_age_s=self.number(sec.get("max_age_s", 0.05), f"{key}.max_age_s", 0.0),
        )
        if a.layout not in ("ee_pose", "joints"):
            raise self.fail(f"{key}.layout", "must be 'ee_pose' or 'joints'")
        if a.source not in ("observed", "command"):
            raise self.fail(f"{key}.source", "must be 'observed' or 'command'")
        return a

    def sync(self, obj: Any, key: str) -> SyncConfig:
        sec = self.section(obj, key, {"max_gap_periods", "clock", "clock_tolerance_s"})
        s = SyncConfig(
            max_gap_periods=self.number(sec.get("max_gap_periods", 3.0), f"{key}.max_gap_periods", 1.0),
            clock=str(sec.get("clock", "auto")),
            clock_tolerance_s=self.number(sec.get("clock_tolerance_s", 1.0), f"{key}.clock_tolerance_s", 0.0),
        )
        if s.clock not in ("auto", "header", "log"):
            raise self.fail(f"{key}.clock", "must be 'auto', 'header' or 'log'")
        return s
