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
#: variation -> what it changes (docs/benchmark-transfer.md)
VARIATIONS = {
    "centre": "block in the centre region, axis-aligned, pad at its default place",
    "left": "block in the left region (+y of the acting arm)",
    "right": "block in the right region (-y of the acting arm)",
    "rotated": "block yawed by 30-60 degrees",
    "pad_moved": "pad at the alternative place (left, nearer the robot)",
    "distractor": "a second, differently coloured block on the table",
}
REGION_Y = {"left": -0.20, "centre": -0.35, "right": -0.50}  # block region centres, metres
BLOCK_X = 0.52
PAD_XY = {"default": (0.66, -0.30), "moved": (0.40, -0.16)}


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


def default_rig(width: int = 640, height: int = 480) -> Rig:
    """A front camera 1.05 m in front of the block region and 1.05 m above the table, 62 deg HFOV."""
    base = Intrinsics.from_fov(width, height, 62.0)
    return Rig(Intrinsics(base.fx, base.fy, base.cx, base.cy, width, height),
               look_at((1.55, -0.30, 1.05), (0.50, -0.33, 0.08)))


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
    """The static scene of one episode. pad: a thin box on the table (the place target).
    table_seed: the table texture. task, variation: names."""

    task: str
    variation: str
    block: Box
    pad: Box
    distractors: tuple[Box, ...] = ()
    table_seed: int = 0
    light_dir: tuple[float, float, float] = (0.4, -0.3, 0.86)


@dataclass(frozen=True)
class WorldConfig:
    """World parameters. block_size metres (cube edge), position jitter metres, yaw jitter radians."""

    block_size: float = 0.045
    block_colour: tuple[int, int, int] = (200, 40, 35)
    pad_size: float = 0.12
    pad_colour: tuple[int, int, int] = (40, 120, 200)
    distractor_colour: tuple[int, int, int] = (60, 170, 70)
    jitter_m: float = 0.02
    yaw_jitter_rad: float = np.radians(8.0)


def check_names(tasks, variations) -> None:
    for t in tasks:
        if t not in TASKS:
            raise BadConfig(None, f"task: unknown {t!r}; known: {', '.join(TASKS)}")
    for v in variations:
        if v not in VARIATIONS:
            raise BadConfig(None, f"variation: unknown {v!r}; known: {', '.join(VARIATIONS)}")


def sample_scene(task: str, variation: str, rng: np.random.Generator, cfg: WorldConfig = WorldConfig()) -> Scene:
    """A random scene of ``variation`` (every random choice comes from ``rng``)."""
    check_names([task], [variation])
    region = variation if variation in REGION_Y else "centre"
    jx, jy = rng.uniform(-cfg.jitter_m, cfg.jitter_m, 2)
    yaw = rng.uniform(-cfg.yaw_jitter_rad, cfg.yaw_jitter_rad)
    if variation == "rotated":
        yaw = rng.choice([-1.0, 1.0]) * rng.uniform(np.radians(30), np.radians(60))
    s = cfg.block_size
    block = Box((BLOCK_X + jx, REGION_Y[region] + jy, s / 2), float(yaw), (s, s, s), cfg.block_colour)
    px, py = PAD_XY["moved" if variation == "pad_moved" else "default"]
    pj = rng.uniform(-cfg.jitter_m / 2, cfg.jitter_m / 2, 2)
    pad = Box((px + pj[0], py + pj[1], 0.002), float(rng.uniform(-0.1, 0.1)), (cfg.pad_size, cfg.pad_size, 0.004),
              cfg.pad_colour)
    distractors: tuple[Box, ...] = ()
    if variation == "distractor":
        d = 0.04
        distractors = (Box((0.46 + rng.uniform(-0.02, 0.02), block.centre[1] - 0.15 + rng.uniform(-0.02, 0.02), d / 2),
                           float(rng.uniform(0, np.pi / 2)), (d, d, d), cfg.distractor_colour),)
    return Scene(task, variation, block, pad, distractors, table_seed=int(rng.integers(2**31)))


def episode_rng(world_seed: int, *keys) -> np.random.Generator:
    """The generator of one episode: a pure function of the world seed and the episode's keys
    (strings / ints), so episodes are reproducible independently of generation order."""
    import hashlib

    words = [int(world_seed)] + [int(hashlib.sha256(str(k).encode()).hexdigest()[:8], 16) for k in keys]
    return np.random.default_rng(np.random.SeedSequence(words))


__all__ = ["TASKS", "VARIATIONS", "Rig", "Box", "Scene", "WorldConfig", "default_rig", "load_rig",
           "save_rig", "sample_scene", "episode_rng", "check_names"]
