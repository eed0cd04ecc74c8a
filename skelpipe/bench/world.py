"""The tabletop world: rig (camera), table, target pad, graspable block, distractors, and the
named variations that place them. Pure data + seeded sampling (no rendering, no I/O except the
rig file).

Frames: the rig base frame (metres; x forward from the robot, y to its left, z up), the table top
is the plane z = 0 and both FR3 arm bases stand on it (embodiment ``base_pose``). The right arm
acts; the benchmark's regions are measured in front of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..camera import Intrinsics, invert_transform, look_at, transform_from_mapping
from ..errors import BadConfig, BadInput

TASKS = ("reach_grasp", "pick_place")
#: variation -> what it changes against the robot demos' scenes (docs/benchmark-transfer.md)
VARIATIONS = {
    "workspace": "the robot demos' scenes: the red block anywhere in the workspace, the green block 10 cm to "
                 "its right (-y), the pad at its place in front of the workspace",
    "pad_moved": "the pad inside the workspace, where the robot demos never place (pick_place)",
    "platform": "the pad raised on a 7 cm platform at its usual place (pick_place)",
    "swapped": "the green block on the red block's left (+y), the side the red one is on in the robot demos",
    "beyond": "extrapolation: the red block 10-14 cm past the workspace's left (+y) edge, where no robot "
              "demo went",
}
#: the variations that move the hand outside the robot workspace (reported apart as extrapolation)
EXTRAPOLATION = ("beyond",)
WORKSPACE_X = (0.44, 0.58)      # the red block's centre in the robot demos, metres (rig base frame)
WORKSPACE_Y = (-0.46, -0.22)
GREEN_DY = 0.10                 # the green block sits this far to the red one's right (-y) ...
GREEN_JITTER_M = 0.015          # ... jittered this much in x and y
PAD_XY = {"default": (0.68, -0.34), "moved": (0.51, -0.26)}
#: pad_moved puts the pad at the workspace's +y end; its red block stays this far (y) from it
PAD_MOVED_BLOCK_Y = (-0.46, -0.37)
PLATFORM_HEIGHT_M = 0.07
BEYOND_Y = (-0.12, -0.08)


@dataclass(frozen=True)
class Rig:
    """The camera: intrinsics (pixels, pinhole, no distortion) and ``T_base_camera`` (optical frame)."""

    intrinsics: Intrinsics
    T_base_camera: np.ndarray

    @property
    def T_camera_base(self) -> np.ndarray:
        return invert_transform(self.T_base_camera)

    def to_yaml(self) -> dict:
        i = self.intrinsics
        return {"image_width": i.width, "image_height": i.height,
                "intrinsics": {"fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy},
                "T_base_camera": {"matrix": np.round(self.T_base_camera, 9).tolist()}}


def default_rig(width: int = 480, height: int = 480) -> Rig:
    """A square camera 0.46 m in front of the workspace and 1.05 m above the table, looking down at
    it (30 deg HFOV): the workspace, the pad and the hand's path fill the frame."""
    base = Intrinsics.from_fov(width, height, 30.0)
    return Rig(Intrinsics(base.fx, base.fy, base.cx, base.cy, width, height),
               look_at((0.95, -0.32, 1.05), (0.49, -0.32, 0.0)))


def load_rig(path: str | Path) -> Rig:
    """Read a rig file: ``image_width``, ``image_height``, ``intrinsics: {fx, fy, cx, cy}`` (px)
    and ``T_base_camera`` (``{matrix}`` / ``{xyz, rpy}`` / ``{xyz, quat_xyzw}``) or
    ``look_at: {eye, target}`` (metres). Raises BadConfig naming the key."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(path, "rig file not found")
    try:
        obj = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise BadInput(path, f"not YAML ({exc.__class__.__name__})") from None
    if not isinstance(obj, dict):
        raise BadConfig(path, "rig file must be a mapping")
    try:
        w, h = int(obj["image_width"]), int(obj["image_height"])
        k = obj["intrinsics"]
        intr = Intrinsics(float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"]), w, h)
    except (KeyError, TypeError, ValueError) as exc:
        raise BadConfig(path, f"image_width, image_height and intrinsics.fx/fy/cx/cy are required ({exc})") from None
    if "T_base_camera" in obj:
        try:
            T = transform_from_mapping(obj["T_base_camera"])
        except (TypeError, ValueError) as exc:
            raise BadConfig(path, f"T_base_camera: {exc}") from None
    elif "look_at" in obj:
        T = look_at(obj["look_at"]["eye"], obj["look_at"]["target"])
    else:
        raise BadConfig(path, "give T_base_camera or look_at")
    return Rig(intr, T)


def save_rig(rig: Rig, path: str | Path) -> Path:
    path = Path(path)
    path.write_text(yaml.safe_dump(rig.to_yaml(), sort_keys=False))
    return path


@dataclass(frozen=True)
class Box:
    """An upright box: centre (3,) metres, yaw radians about z, size (3,) metres, colour RGB 0-255."""

    centre: tuple[float, float, float]
    yaw: float
    size: tuple[float, float, float]
    colour: tuple[int, int, int]

    def pose(self) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        T[:3, 3] = self.centre
        return T


@dataclass(frozen=True)
class Scene:
    """The static scene of one episode. block: the red block (the one to pick); pad: a thin box
    (the place target) on the table or on a platform; distractors: other blocks (they are not
    picked); platforms: boxes the pad may stand on. table_seed: the table texture. task,
    variation: names."""

    task: str
    variation: str
    block: Box
    pad: Box
    distractors: tuple[Box, ...] = ()
    table_seed: int = 0
    platforms: tuple[Box, ...] = ()
    light_dir: tuple[float, float, float] = (0.4, -0.3, 0.86)


@dataclass(frozen=True)
class WorldConfig:
    """World parameters. block_size metres (cube edge), position jitter metres, yaw jitter radians."""

    block_size: float = 0.045
    block_colour: tuple[int, int, int] = (200, 40, 35)
    pad_size: float = 0.12
    pad_colour: tuple[int, int, int] = (40, 120, 200)
    distractor_size: float = 0.04
    distractor_colour: tuple[int, int, int] = (60, 170, 70)
    platform_colour: tuple[int, int, int] = (150, 152, 158)
    pad_jitter_m: float = 0.01
    yaw_jitter_rad: float = np.radians(8.0)


def check_names(tasks, variations) -> None:
    for t in tasks:
        if t not in TASKS:
            raise BadConfig(None, f"task: unknown {t!r}; known: {', '.join(TASKS)}")
    for v in variations:
        if v not in VARIATIONS:
            raise BadConfig(None, f"variation: unknown {v!r}; known: {', '.join(VARIATIONS)}")


def sample_scene(task: str, variation: str, rng: np.random.Generator, cfg: WorldConfig = WorldConfig()) -> Scene:
    """A random scene of ``variation`` (every random choice comes from ``rng``): the red block's
    centre uniform over its region (the workspace, or the variation's), its yaw within
    ``yaw_jitter_rad``, the green block ``GREEN_DY`` to its side, the pad at its place."""
    check_names([task], [variation])
    ys = {"pad_moved": PAD_MOVED_BLOCK_Y, "beyond": BEYOND_Y}.get(variation, WORKSPACE_Y)
    bx, by = rng.uniform(*WORKSPACE_X), rng.uniform(*ys)
    yaw = rng.uniform(-cfg.yaw_jitter_rad, cfg.yaw_jitter_rad)
    s = cfg.block_size
    block = Box((float(bx), float(by), s / 2), float(yaw), (s, s, s), cfg.block_colour)
    side = 1.0 if variation == "swapped" else -1.0
    gx, gy = rng.uniform(-GREEN_JITTER_M, GREEN_JITTER_M, 2)
    d = cfg.distractor_size
    green = Box((float(bx + gx), float(by + side * GREEN_DY + gy), d / 2), float(rng.uniform(0, np.pi / 2)),
                (d, d, d), cfg.distractor_colour)
    px, py = PAD_XY["moved" if variation == "pad_moved" else "default"]
    pj = rng.uniform(-cfg.pad_jitter_m, cfg.pad_jitter_m, 2)
    lift = PLATFORM_HEIGHT_M if variation == "platform" else 0.0
    pad = Box((float(px + pj[0]), float(py + pj[1]), lift + 0.002), float(rng.uniform(-0.1, 0.1)),
              (cfg.pad_size, cfg.pad_size, 0.004), cfg.pad_colour)
    platforms: tuple[Box, ...] = ()
    if lift:
        w = cfg.pad_size + 0.03
        platforms = (Box((pad.centre[0], pad.centre[1], lift / 2), pad.yaw, (w, w, lift), cfg.platform_colour),)
    return Scene(task, variation, block, pad, (green,), table_seed=int(rng.integers(2**31)), platforms=platforms)


def robot_goal_scene(scene: Scene, cfg: WorldConfig = WorldConfig()) -> Scene:
    """The scene as the robot demos would read it: what a policy that repeats the robot demos'
    goals aims for. The pad goes back to its usual place on the table (pad_moved, platform: a
    plan for this scene descends into the platform), and the block on the red one's usual side
    is taken for the red one (swapped: the green block). Other variations are unchanged."""
    from dataclasses import replace

    pad = scene.pad
    if scene.variation in ("pad_moved", "platform"):
        dx, dy = np.subtract(PAD_XY["default"], PAD_XY["moved" if scene.variation == "pad_moved" else "default"])
        pad = replace(pad, centre=(pad.centre[0] + dx, pad.centre[1] + dy, 0.002))
    block = scene.block
    if scene.variation == "swapped":
        g = scene.distractors[0]
        block = replace(block, centre=(g.centre[0], g.centre[1], block.size[2] / 2))
    return replace(scene, block=block, pad=pad, platforms=())


def scene_from_json(obj: dict) -> Scene:
    """The inverse of ``dataclasses.asdict(scene)`` after a JSON round trip (``world.json``)."""
    box = lambda d: Box(tuple(d["centre"]), float(d["yaw"]), tuple(d["size"]), tuple(d["colour"]))
    return Scene(obj["task"], obj["variation"], box(obj["block"]), box(obj["pad"]),
                 distractors=tuple(box(d) for d in obj["distractors"]), table_seed=int(obj["table_seed"]),
                 platforms=tuple(box(d) for d in obj.get("platforms", ())), light_dir=tuple(obj["light_dir"]))


def episode_rng(world_seed: int, *keys) -> np.random.Generator:
    """The generator of one episode: a pure function of the world seed and the episode's keys
    (strings / ints), so episodes are reproducible independently of generation order."""
    import hashlib

    words = [int(world_seed)] + [int(hashlib.sha256(str(k).encode()).hexdigest()[:8], 16) for k in keys]
    return np.random.default_rng(np.random.SeedSequence(words))


__all__ = ["TASKS", "VARIATIONS", "EXTRAPOLATION", "Rig", "Box", "Scene", "WorldConfig", "default_rig", "load_rig",
           "save_rig", "sample_scene", "robot_goal_scene", "scene_from_json", "episode_rng", "check_names"]
