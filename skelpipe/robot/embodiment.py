"""The embodiment config: which URDFs, joints, topics, camera and action layout a robot rig has.

A YAML file (bundled ones live in ``skelpipe/embodiments/``), validated on load by the pydantic
models below (their JSON Schema: ``skelpipe config-schema embodiment``), then against the URDFs:
every error is a one-line :class:`BadConfig` naming the dotted key
(``hands.left.keypoints.thumb_ip: ... has no link ...``). The loaded config is the frozen
dataclasses below (poses as (4, 4) arrays, paths resolved).
The format is documented in ``docs/embodiment.md``. Relative URDF/calibration paths resolve
against the config file's folder, then against each folder of ``$SKELPIPE_URDF_PATH``.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StringConstraints,
    ValidationError,
    create_model,
    model_validator,
)

from ..camera import make_transform, quat_to_matrix, rpy_to_matrix
from ..config import one_line
from ..errors import BadConfig
from ..skeleton import HANDS, KEYPOINT_NAMES
from .urdf import Coupling, validate_embodiment_urdfs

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
    ee_frame: "hand_root", "flange" or a hand link name. last_frames (source "observed"): the last
    ``horizon`` frames have no later state: "drop" them, or "hold" (their action is the last state's).
    """

    layout: str = "ee_pose"
    source: str = "observed"
    horizon: int = 1
    ee_frame: str = "hand_root"
    command_topics: tuple[str, ...] = ()
    max_age_s: float = 0.05
    last_frames: str = "drop"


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
        raw = copy.deepcopy(_parse_yaml(path.read_text()))    # overrides edit it
    except yaml.YAMLError as exc:
        raise BadConfig(path, f"not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(raw, dict):
        raise BadConfig(path, "the embodiment config must be a mapping")
    for key, value in (overrides or {}).items():
        _set_dotted(raw, key, value)
    try:
        model = EmbodimentModel.model_validate(raw)
    except ValidationError as exc:
        raise BadConfig(path, one_line(exc, known=_KNOWN_KEYS)) from None
    return _Builder(path).embodiment(model, raw)


@lru_cache(maxsize=16)
def _parse_yaml(text: str) -> Any:
    """The YAML document (libyaml's parser where PyYAML has it: pure-Python parsing took ~45 ms,
    paid again for every recording a worker converts); cached per process by text."""
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def embodiment_json_schema() -> dict[str, Any]:
    """The JSON Schema of the embodiment YAML (for editors: validation and completion)."""
    schema = EmbodimentModel.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema


def _set_dotted(obj: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    for p in parts[:-1]:
        obj = obj.setdefault(p, {})
    obj[parts[-1]] = value


# ---- the YAML schema (pydantic) ----------------------------------------------------------------

def _one_or_many(v: Any) -> Any:
    return [v] if isinstance(v, str) else v


def _keypoint_shorthand(v: Any) -> Any:
    if v is None or v == "missing":
        return {"missing": True}
    return {"link": v} if isinstance(v, str) else v


Name = Annotated[str, StringConstraints(min_length=1)]
Names = Annotated[list[Name], BeforeValidator(_one_or_many, json_schema_input_type=Name | list[Name])]
Number = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = Annotated[list[Number], Field(min_length=3, max_length=3)]
Vec4 = Annotated[list[Number], Field(min_length=4, max_length=4)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class PoseModel(_Model):
    """A rigid transform: {xyz: [m], rpy: [rad]}, {xyz, quat_xyzw} or {matrix: 4 rows of 4}."""

    xyz: Vec3 | None = None
    rpy: Vec3 | None = None
    quat_xyzw: Vec4 | None = None
    matrix: Annotated[list[Vec4], Field(min_length=4, max_length=4)] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> PoseModel:
        if self.matrix is not None:
            if self.xyz is not None or self.rpy is not None or self.quat_xyzw is not None:
                raise ValueError("give matrix alone, or xyz with rpy or quat_xyzw")
            if not np.allclose(self.matrix[3], [0, 0, 0, 1]):
                raise ValueError("matrix: last row must be 0 0 0 1")
        if self.rpy is not None and self.quat_xyzw is not None:
            raise ValueError("give rpy or quat_xyzw, not both")
        return self

    def matrix4(self) -> np.ndarray:
        if self.matrix is not None:
            return np.array(self.matrix, dtype=np.float64)
        R = quat_to_matrix(self.quat_xyzw) if self.quat_xyzw is not None else rpy_to_matrix(self.rpy or (0, 0, 0))
        return make_transform(R, self.xyz or (0, 0, 0))


class ArmModel(_Model):
    urdf: Name
    flange_link: Name
    joint_names: Names
    base_pose: PoseModel = PoseModel()
    root_link: str | None = None
    recorded_prefix: str | None = None


class ArmsModel(_Model):
    left: ArmModel | None = None
    right: ArmModel | None = None


class KeypointModel(_Model):
    """One keypoint: a link origin (+ offset, metres), a lerp between two links, or missing.
    Shorthands: ``link_name`` and ``missing`` (or null)."""

    link: Name | None = None
    offset: Vec3 | None = None
    lerp: Annotated[list[Name], Field(min_length=2, max_length=2)] | None = None
    fraction: Annotated[Number, Field(ge=0.0, le=1.0)] | None = None
    missing: Literal[True] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> KeypointModel:
        if self.missing:
            if self.link or self.lerp or self.offset or self.fraction is not None:
                raise ValueError("a missing keypoint has no link, lerp, offset or fraction")
        elif self.lerp is not None:
            if self.link is not None or self.offset is not None:
                raise ValueError("use either lerp (+ fraction) or link (+ offset), not both")
        elif self.link is None:
            raise ValueError("needs 'link' or 'lerp' (or the string 'missing')")
        elif self.fraction is not None:
            raise ValueError("fraction goes with lerp")
        return self


Keypoint = Annotated[KeypointModel, BeforeValidator(
    _keypoint_shorthand, json_schema_input_type=Name | None | KeypointModel)]
KeypointsModel = create_model("KeypointsModel", __base__=_Model, **{n: (Keypoint, ...) for n in KEYPOINT_NAMES})


class CouplingModel(_Model):
    source: Name
    multiplier: Number = 1.0
    offset: Number = 0.0


class HandModel(_Model):
    urdf: Name
    root_link: Name
    joint_names: Names
    keypoints: KeypointsModel
    mount: PoseModel = PoseModel()
    coupled: dict[Name, CouplingModel] = {}
    recorded_prefix: str | None = None


class HandsModel(_Model):
    left: HandModel | None = None
    right: HandModel | None = None


class TfFramesModel(_Model):
    parent: Name
    child: Name


class ExtrinsicsModel(PoseModel):
    """T_base_camera: a pose, ``{file: path}`` or ``{tf: {parent, child}}``."""

    tf: TfFramesModel | None = None
    file: Name | None = None

    @model_validator(mode="after")
    def _one_source(self) -> ExtrinsicsModel:
        pose = any(v is not None for v in (self.xyz, self.rpy, self.quat_xyzw, self.matrix))
        if (self.tf is not None) + (self.file is not None) + pose > 1:
            raise ValueError("give one of tf, file or a pose")
        return self


class ResizeModel(_Model):
    width: Annotated[int, Field(ge=2, multiple_of=2)]
    height: Annotated[int, Field(ge=2, multiple_of=2)]
    mode: Literal["stretch", "crop"] = "stretch"


class CameraModel(_Model):
    image_topic: Name
    extrinsics: ExtrinsicsModel
    info_topic: Name | None = None
    intrinsics_file: Name | None = None
    resize: ResizeModel | None = None

    @model_validator(mode="after")
    def _one_intrinsics(self) -> CameraModel:
        if (self.info_topic is None) == (self.intrinsics_file is None):
            raise ValueError("give exactly one of info_topic or intrinsics_file")
        return self


class ActionsModel(_Model):
    layout: Literal["ee_pose", "joints"] = "ee_pose"
    source: Literal["observed", "command"] = "observed"
    horizon: Annotated[int, Field(ge=1)] = 1
    ee_frame: Name = "hand_root"
    command_topics: Names | None = None
    max_age_s: Annotated[Number, Field(ge=0.0)] = 0.05
    last_frames: Literal["drop", "hold"] = "drop"

    @model_validator(mode="after")
    def _commands(self) -> ActionsModel:
        if self.source == "command" and not self.command_topics:
            raise ValueError("command_topics: required when source is 'command'")
        return self


class SyncModel(_Model):
    max_gap_periods: Annotated[Number, Field(ge=1.0)] = 3.0
    clock: Literal["auto", "header", "log"] = "auto"
    clock_tolerance_s: Annotated[Number, Field(ge=0.0)] = 1.0


class EmbodimentModel(_Model):
    """A skelpipe embodiment config (docs/embodiment.md)."""

    model_config = ConfigDict(extra="forbid", strict=True, title="skelpipe embodiment")

    name: Name
    arms: ArmsModel
    camera: CameraModel
    joint_state_topics: Names
    robot_type: Name | None = None
    base_frame: Name = "base"
    hands: HandsModel = HandsModel()
    tf_topics: Names = ["/tf"]
    tf_static_topics: Names = ["/tf_static"]
    actions: ActionsModel = ActionsModel()
    sync: SyncModel = SyncModel()
    description: str | None = None


def _all_keys(model: type[BaseModel], out: set[str]) -> set[str]:
    for name, f in model.model_fields.items():
        out.add(name)
        for t in getattr(f.annotation, "__args__", ()) + (f.annotation,):
            if isinstance(t, type) and issubclass(t, BaseModel):
                _all_keys(t, out)
    return out


_KNOWN_KEYS = sorted(_all_keys(EmbodimentModel, set()) | set(KEYPOINT_NAMES))


class _Builder:
    """Validated model -> the frozen dataclasses: resolves files, builds poses, checks URDFs."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, problem: str) -> BadConfig:
        return BadConfig(self.path, f"{key}: {problem}")

    def file(self, value: str, key: str) -> Path:
        rel = Path(os.path.expandvars(os.path.expanduser(value)))
        candidates = [rel] if rel.is_absolute() else [self.path.parent / rel] + [
            Path(d) / rel for d in os.environ.get(URDF_PATH_ENV, "").split(os.pathsep) if d]
        for c in candidates:
            if c.is_file():
                return c.resolve()
        where = ", ".join(str(c) for c in candidates)
        raise self.fail(key, f"file not found (looked in {where}; set ${URDF_PATH_ENV} or override the key)")

    def embodiment(self, m: EmbodimentModel, raw: dict) -> Embodiment:
        arms = {s: self.arm(a, f"arms.{s}") for s in SIDES if (a := getattr(m.arms, s)) is not None}
        if not arms:
            raise self.fail("arms", "at least one of left/right is required")
        hands = {}
        for s in SIDES:
            h = getattr(m.hands, s)
            if h is not None:
                if s not in arms:
                    raise self.fail(f"hands.{s}", f"a hand needs an arm on the same side (arms.{s})")
                hands[s] = self.hand(h, f"hands.{s}")
        a = m.actions
        emb = Embodiment(
            name=m.name, robot_type=m.robot_type or m.name, path=self.path, base_frame=m.base_frame,
            arms=arms, hands=hands, camera=self.camera(m.camera, "camera"),
            joint_state_topics=tuple(m.joint_state_topics), tf_topics=tuple(m.tf_topics),
            tf_static_topics=tuple(m.tf_static_topics),
            actions=ActionConfig(a.layout, a.source, a.horizon, a.ee_frame, tuple(a.command_topics or ()),
                                 a.max_age_s, a.last_frames),
            sync=SyncConfig(m.sync.max_gap_periods, m.sync.clock, m.sync.clock_tolerance_s),
            raw=raw,
        )
        tf = emb.camera.extrinsics_tf
        if tf is not None and tf[0].lstrip("/") != emb.base_frame.lstrip("/"):
            raise self.fail("camera.extrinsics.tf.parent", f"{tf[0]!r} is not base_frame {emb.base_frame!r} "
                                                           "(T_base_camera is looked up from the base frame)")
        validate_embodiment_urdfs(emb, self.fail)                 # URDF-dependent checks
        return emb

    def arm(self, a: ArmModel, key: str) -> ArmConfig:
        return ArmConfig(urdf=self.file(a.urdf, f"{key}.urdf"), flange_link=a.flange_link,
                         joint_names=tuple(a.joint_names), base_pose=a.base_pose.matrix4(),
                         root_link=a.root_link or "", recorded_prefix=a.recorded_prefix or "")

    def hand(self, h: HandModel, key: str) -> HandConfig:
        sources = []
        for name in KEYPOINT_NAMES:
            k: KeypointModel = getattr(h.keypoints, name)
            if k.missing:
                sources.append(KeypointSource("missing"))
            elif k.lerp is not None:
                sources.append(KeypointSource("lerp", link=k.lerp[0], link_b=k.lerp[1],
                                              fraction=0.5 if k.fraction is None else k.fraction))
            else:
                sources.append(KeypointSource("link", link=k.link, offset=tuple(k.offset or (0.0, 0.0, 0.0))))
        return HandConfig(urdf=self.file(h.urdf, f"{key}.urdf"), root_link=h.root_link,
                          joint_names=tuple(h.joint_names), keypoints=tuple(sources), mount=h.mount.matrix4(),
                          couplings=tuple(Coupling(j, c.source, c.multiplier, c.offset) for j, c in h.coupled.items()),
                          recorded_prefix=h.recorded_prefix or "")

    def camera(self, c: CameraModel, key: str) -> CameraConfig:
        e = c.extrinsics
        matrix, tf_pair = None, None
        if e.tf is not None:
            tf_pair = (e.tf.parent, e.tf.child)
        elif e.file is not None:
            from ..camera import load_transform

            matrix = load_transform(self.file(e.file, f"{key}.extrinsics.file"))
        else:
            matrix = e.matrix4()
        return CameraConfig(
            image_topic=c.image_topic, info_topic=c.info_topic,
            intrinsics_file=self.file(c.intrinsics_file, f"{key}.intrinsics_file") if c.intrinsics_file else None,
            extrinsics=matrix, extrinsics_tf=tf_pair,
            resize=(c.resize.width, c.resize.height, c.resize.mode) if c.resize else None)
