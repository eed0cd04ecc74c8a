"""Renders the world at the rig's camera with OpenCV: a textured table, shaded boxes with soft
shadows, and the robot (arm links + hand bones) or the human hand (skin silhouette + forearm).

Pure functions of their inputs: identical states give identical frames (no global state, no
randomness beyond the scene's ``table_seed``). Painter's algorithm: primitives are drawn far to
near by camera depth. Frames are (H, W, 3) uint8 RGB.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from ..camera import transform_points
from ..skeleton import BONES
from .world import Box, Rig, Scene

TABLE_X = (0.10, 1.05)
TABLE_Y = (-0.95, 0.45)
SKIN = (224, 172, 140)
ROBOT_ARM = (222, 224, 228)
ROBOT_HAND = (70, 72, 78)
SUB = 4  # fixed-point subpixel bits for cv2 drawing


@lru_cache(maxsize=8)
def table_texture(seed: int, size: int = 512) -> np.ndarray:
    """A wood-like (size, size, 3) uint8 texture: grain stripes, knots and noise from ``seed``."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    warp = cv2.GaussianBlur(rng.normal(0, 1, (size, size)).astype(np.float32), (0, 0), 25) * 40
    grain = np.sin((y * 60 + warp) * np.pi) * 0.5 + 0.5
    fine = cv2.GaussianBlur(rng.normal(0, 1, (size, size)).astype(np.float32), (0, 0), 1.2)
    base = np.array([176, 132, 92], np.float32)
    img = base[None, None] * (0.82 + 0.12 * grain[..., None] + 0.03 * fine[..., None])
    planks = ((x * 5).astype(int) % 2 == 0)[..., None]
    img = np.where(planks, img * 0.96, img)
    img[(np.abs((x * 5) % 1.0) < 0.006)] *= 0.6
    return np.clip(img, 0, 255).astype(np.uint8)


def _project(rig: Rig, pts_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) base -> (N, 2) pixels and (N,) depth metres."""
    cam = transform_points(rig.T_camera_base, np.asarray(pts_base, dtype=np.float64))
    z = np.maximum(cam[:, 2], 1e-4)
    K = rig.intrinsics
    return np.stack([K.fx * cam[:, 0] / z + K.cx, K.fy * cam[:, 1] / z + K.cy], axis=1), cam[:, 2]


def _shade(colour, normal_base: np.ndarray, light: np.ndarray, ambient: float = 0.45) -> tuple[int, int, int]:
    lam = max(0.0, float(np.dot(normal_base, light)))
    k = ambient + (1 - ambient) * lam
    return tuple(int(min(255, c * k)) for c in colour)


@dataclass(frozen=True)
class Capsule:
    """A limb segment: ends (3,) metres in base, radius metres, colour RGB."""

    a: np.ndarray
    b: np.ndarray
    radius: float
    colour: tuple[int, int, int]


def _box_faces(box: Box) -> list[tuple[np.ndarray, np.ndarray]]:
    """The six faces: ((4, 3) corners in base, (3,) outward normal)."""
    T = box.pose()
    h = np.asarray(box.size) / 2
    faces = []
    for axis in range(3):
        for sign in (-1, 1):
            n = np.zeros(3)
            n[axis] = sign
            u, v = [a for a in range(3) if a != axis]
            corners = []
            for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[u], p[v] = sign * h[axis], du * h[u], dv * h[v]
                corners.append(p)
            faces.append((transform_points(T, np.array(corners)), T[:3, :3] @ n))
    return faces


def _fill(img: np.ndarray, px: np.ndarray, colour) -> None:
    pts = np.round(px * (1 << SUB)).astype(np.int32)
    cv2.fillConvexPoly(img, pts, colour, cv2.LINE_AA, SUB)


def _draw_table(img: np.ndarray, rig: Rig, seed: int) -> None:
    tex = table_texture(seed)
    s = tex.shape[0] - 1
    corners = np.array([[TABLE_X[0], TABLE_Y[0], 0], [TABLE_X[1], TABLE_Y[0], 0],
                        [TABLE_X[1], TABLE_Y[1], 0], [TABLE_X[0], TABLE_Y[1], 0]], dtype=np.float64)
    px, depth = _project(rig, corners)
    if (depth <= 0.05).any():
        return
    H = cv2.getPerspectiveTransform(np.float32([[0, 0], [s, 0], [s, s], [0, s]]), px.astype(np.float32))
    h, w = img.shape[:2]
    warped = cv2.warpPerspective(tex, H, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    mask = cv2.warpPerspective(np.full(tex.shape[:2], 255, np.uint8), H, (w, h), flags=cv2.INTER_LINEAR)
    a = mask[..., None].astype(np.float32) / 255.0
    img[:] = (warped * a + img * (1 - a)).astype(np.uint8)


def _shadow_hull(mask: np.ndarray, rig: Rig, pts: np.ndarray, light: np.ndarray, ground_z: float) -> None:
    """Fill into ``mask`` the convex hull of ``pts`` projected along the light onto z = ground_z."""
    t = (pts[:, 2] - ground_z) / max(light[2], 1e-3)
    ground = pts - t[:, None] * light
    ground[:, 2] = ground_z
    px, depth = _project(rig, ground)
    if (depth <= 0.05).any():
        return
    _fill(mask, cv2.convexHull(px.astype(np.float32)).reshape(-1, 2), 255)


def _apply_shadows(img: np.ndarray, masks_strengths) -> None:
    """Darken by the blurred masks: one blur per mask, the darkest shadow wins."""
    a = np.zeros(img.shape[:2], np.float32)
    for mask, strength in masks_strengths:
        a = np.maximum(a, cv2.GaussianBlur(mask, (0, 0), 3).astype(np.float32) * (strength / 255.0))
    img[:] = (img * (1 - a[..., None])).astype(np.uint8)


def render_scene(rig: Rig, scene: Scene, block: Box, capsules: list[Capsule] = (),
                 palms: list[tuple[np.ndarray, tuple[int, int, int]]] = ()) -> np.ndarray:
    """One frame: (H, W, 3) uint8 RGB. block: the block's current box (it may be held); capsules:
    limb segments (robot links, finger bones); palms: filled polygons ((K, 3) base points, colour)."""
    W, H = rig.intrinsics.width, rig.intrinsics.height
    light = np.asarray(scene.light_dir, dtype=np.float64)
    light /= np.linalg.norm(light)
    y = np.linspace(0, 1, H, dtype=np.float32)[:, None, None]
    img = np.broadcast_to((np.array([205, 210, 216], np.float32) * (1 - 0.25 * y)), (H, W, 3)).astype(np.uint8).copy()
    _draw_table(img, rig, scene.table_seed)
    boxes = list(scene.platforms) + [scene.pad] + list(scene.distractors) + [block]
    # shadows on the table (pad is flat and casts none): objects dark, limbs lighter
    objects, limbs = np.zeros((H, W), np.uint8), np.zeros((H, W), np.uint8)
    for b in boxes:
        if b is scene.pad:
            continue
        _shadow_hull(objects, rig, np.concatenate([f[0] for f in _box_faces(b)]), light, 0.0)
    for c in capsules:
        _shadow_hull(limbs, rig, np.stack([c.a, c.b]), light, 0.0)
    _apply_shadows(img, [(objects, 0.42), (limbs, 0.18)])
    cam_eye = rig.T_base_camera[:3, 3]
    prims: list[tuple[float, str, object]] = []
    for b in boxes:
        for corners, n in _box_faces(b):
            centre = corners.mean(0)
            if np.dot(n, cam_eye - centre) <= 0:
                continue  # back face
            _, d = _project(rig, centre[None])
            prims.append((float(d[0]), "poly", (corners, _shade(b.colour, n, light))))
    for pts, colour in palms:
        _, d = _project(rig, pts)
        prims.append((float(d.mean()), "poly", (pts, colour)))
    for c in capsules:
        _, d = _project(rig, np.stack([c.a, c.b]))
        prims.append((float(d.mean()), "capsule", c))
    for _, kind, p in sorted(prims, key=lambda e: -e[0]):
        if kind == "poly":
            corners, colour = p
            px, d = _project(rig, corners)
            if (d > 0.05).all():
                _fill(img, px, colour)
        else:
            _draw_capsule(img, rig, p, light)
    return img


def _draw_capsule(img: np.ndarray, rig: Rig, c: Capsule, light: np.ndarray) -> None:
    px, d = _project(rig, np.stack([c.a, c.b]))
    if (d <= 0.05).any():
        return
    r_px = float(rig.intrinsics.fx * c.radius / d.mean())
    a, b = (np.round(p * (1 << SUB)).astype(np.int32) for p in px)
    dark = tuple(int(v * 0.62) for v in c.colour)
    thick = max(1, int(round(2 * r_px)))
    cv2.line(img, tuple(a), tuple(b), dark, thick, cv2.LINE_AA, SUB)
    for p in (a, b):
        cv2.circle(img, tuple(p), max(1, int(round(r_px))) << SUB, dark, -1, cv2.LINE_AA, SUB)
    lit = _shade(c.colour, light, light, ambient=0.75)
    cv2.line(img, tuple(a), tuple(b), lit, max(1, int(round(1.2 * r_px))), cv2.LINE_AA, SUB)


# ---- the hands as primitives -----------------------------------------------------------------

PALM = (0, 1, 5, 9, 13, 17)


def hand_capsules(kp: np.ndarray, colour, radius_m: float, palm_colour) -> tuple[list[Capsule], list]:
    """Finger bones of (21, 3) keypoints as capsules plus the palm polygon."""
    caps = [Capsule(kp[i], kp[j], radius_m * (0.8 if j % 4 == 0 else 1.0), colour) for i, j in BONES
            if np.isfinite(kp[i]).all() and np.isfinite(kp[j]).all()]
    return caps, [(kp[list(PALM)], palm_colour)]


def human_primitives(kp: np.ndarray, forearm_dir: np.ndarray, hand_length_m: float) -> tuple[list[Capsule], list]:
    """A skin-coloured human hand: fingers ~8 mm radius at an 18 cm hand, the palm, the forearm
    going from the wrist along ``forearm_dir`` (base frame; the hand's +y), raised toward +z."""
    scale = hand_length_m / 0.18
    caps, palms = hand_capsules(kp, SKIN, 0.0085 * scale, tuple(int(v * 0.93) for v in SKIN))
    wrist = kp[0]
    forearm_dir = np.asarray(forearm_dir, dtype=np.float64) + np.array([0.0, 0.0, 0.9])  # raised elbow
    forearm_dir /= np.linalg.norm(forearm_dir)
    caps.insert(0, Capsule(wrist + 0.01 * forearm_dir, wrist + 0.30 * forearm_dir, 0.028 * scale,
                           tuple(int(v * 0.95) for v in SKIN)))
    return caps, palms


def robot_primitives(arm_links: list[np.ndarray], hand_kp: np.ndarray) -> tuple[list[Capsule], list]:
    """The FR3 as capsules through its link origins (base first) plus the hand's bones."""
    radii = [0.07, 0.065, 0.06, 0.055, 0.05, 0.05, 0.045, 0.04, 0.035]
    caps = [Capsule(arm_links[i], arm_links[i + 1], radii[min(i, len(radii) - 1)], ROBOT_ARM)
            for i in range(len(arm_links) - 1) if np.linalg.norm(arm_links[i + 1] - arm_links[i]) > 1e-4]
    hcaps, palms = hand_capsules(hand_kp, ROBOT_HAND, 0.009, (90, 92, 98))
    return caps + hcaps, palms
