"""Scene-grounded skeleton overlays: 2.5-D hand keypoints drawn onto RGB frames (pure, OpenCV).

The paper: valid keypoints and their connections are drawn on each RGB image; visible elements
are rendered in depth order with depth-adaptive marker sizes; valid out-of-frame points stay only
in the structured representation. Here that means:

- Elements are the 40 bones and 42 joints of both hands, drawn far to near (painter's order).
  A joint's depth key is its own depth; a bone's key is the depth of its *farther* end, so a
  joint marker is never hidden by its own bones. On equal keys bones go first.
- Sizes follow the pinhole scale ``f / d``: marker radius ``f * joint_radius_m / d`` and bone
  width ``f * bone_width_m / d`` pixels, clamped to the style's pixel limits, with
  ``f = sqrt(fx * fy)`` of the image being drawn on. A bone is a tapered quad whose width at
  each end follows that end's depth. OpenCV's anti-aliasing adds a soft edge of about half a
  pixel around each shape.
- Colours come from :mod:`skelpipe.skeleton` (finger colour, tinted per hand; a bone takes its
  child's colour), the same for humans and robots. All drawing is anti-aliased.
- A joint whose centre lies outside the image is not drawn; a bone with an end outside the image
  is clipped at the border; invalid points (and their bones) are not drawn at all.

:class:`~skelpipe.frame_transform.FrameTransform` maps stored frames (and their keypoints and
intrinsics) to the rendered size, by a plain resize of the whole frame (default) or a centred crop
followed by a resize: the same geometry ingest-robot uses for ``camera.resize``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from .camera import Intrinsics
from .frame_transform import FRAME_TRANSFORM_MODES, FrameTransform  # noqa: F401  (re-exported)
from .skeleton import BONES, NUM_HANDS, NUM_KEYPOINTS, colour_table

#: Fixed-point bits handed to OpenCV so centres and radii keep sub-pixel precision.
_SHIFT = 4
_ONE = 1 << _SHIFT

_COLOURS = colour_table()  # (2, 21, 3) uint8 RGB
_BONE_PARENT = np.array([p for p, _ in BONES], dtype=np.int64)  # (20,)
_BONE_CHILD = np.array([c for _, c in BONES], dtype=np.int64)  # (20,)


# ---- style ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class OverlayStyle:
    """How skeletons are drawn.

    joint_radius_m, bone_width_m: physical marker radius and bone width in metres; the pixel size
    is ``f * size_m / depth_m``. min_/max_*_px: clamps in pixels of the image drawn on.
    draw_joints, draw_bones: switch either element kind off.
    """

    joint_radius_m: float = 0.008
    bone_width_m: float = 0.006
    min_joint_radius_px: float = 2.0
    max_joint_radius_px: float = 12.0
    min_bone_width_px: float = 1.0
    max_bone_width_px: float = 8.0
    draw_joints: bool = True
    draw_bones: bool = True

    def __post_init__(self) -> None:
        if not (self.joint_radius_m > 0 and self.bone_width_m > 0):
            raise ValueError("joint_radius_m and bone_width_m must be positive")
        if not 0 < self.min_joint_radius_px <= self.max_joint_radius_px:
            raise ValueError("need 0 < min_joint_radius_px <= max_joint_radius_px")
        if not 0 < self.min_bone_width_px <= self.max_bone_width_px:
            raise ValueError("need 0 < min_bone_width_px <= max_bone_width_px")

    def joint_radius_px(self, focal_px: float, depth_m: np.ndarray) -> np.ndarray:
        """Marker radius in pixels for (N,) depths in metres -> (N,) float64."""
        return np.clip(focal_px * self.joint_radius_m / np.asarray(depth_m, dtype=np.float64),
                       self.min_joint_radius_px, self.max_joint_radius_px)

    def bone_width_px(self, focal_px: float, depth_m: np.ndarray) -> np.ndarray:
        """Bone width in pixels for (N,) depths in metres -> (N,) float64."""
        return np.clip(focal_px * self.bone_width_m / np.asarray(depth_m, dtype=np.float64),
                       self.min_bone_width_px, self.max_bone_width_px)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def named(name: str) -> OverlayStyle:
        """A preset by name (see :data:`STYLES`); raises KeyError listing the known names."""
        if name not in STYLES:
            raise KeyError(f"unknown overlay style {name!r}; known: {', '.join(sorted(STYLES))}")
        return STYLES[name]


#: Named presets for ``--style``.
STYLES: dict[str, OverlayStyle] = {
    "default": OverlayStyle(),
    "thin": OverlayStyle(joint_radius_m=0.005, bone_width_m=0.003, min_joint_radius_px=1.5,
                         max_joint_radius_px=8.0, max_bone_width_px=4.0),
    "bold": OverlayStyle(joint_radius_m=0.012, bone_width_m=0.009, min_joint_radius_px=3.0,
                         max_joint_radius_px=16.0, min_bone_width_px=2.0, max_bone_width_px=12.0),
    "joints": OverlayStyle(draw_bones=False),
}


# ---- drawing -------------------------------------------------------------------------------

@dataclass(frozen=True)
class DrawList:
    """The elements of one frame's overlay in drawing order (far to near).

    kind: (N,) 0 = bone, 1 = joint. hand, index: (N,) hand and keypoint (joint) or bone index.
    depth_key: (N,) metres. start, end: (N, 2) pixels (a joint has start == end).
    size_start, size_end: (N,) pixels, a joint's radius (both) or a bone's width at each end.
    colour: (N, 3) uint8 RGB.
    """

    kind: np.ndarray
    hand: np.ndarray
    index: np.ndarray
    depth_key: np.ndarray
    start: np.ndarray
    end: np.ndarray
    size_start: np.ndarray
    size_end: np.ndarray
    colour: np.ndarray


def plan_overlay(keypoints: np.ndarray, intrinsics: Intrinsics,
                 style: OverlayStyle = OverlayStyle()) -> DrawList:
    """Decide what to draw, where, how big, and in which order (no pixels touched).

    keypoints: (2, 21, 4) ``(u, v, d, valid)`` in the normalised coordinates of the image the
    intrinsics describe (``x = u * width``), d in metres.
    """
    kp = np.asarray(keypoints, dtype=np.float64).reshape(NUM_HANDS, NUM_KEYPOINTS, 4)
    width, height = intrinsics.width, intrinsics.height
    focal = math.sqrt(intrinsics.fx * intrinsics.fy)
    x, y, d = kp[..., 0] * width, kp[..., 1] * height, kp[..., 2]  # (2, 21) px, px, m
    valid = (kp[..., 3] > 0.5) & np.isfinite(x) & np.isfinite(y) & np.isfinite(d) & (d > 0)
    inside = valid & (x >= -0.5) & (x < width - 0.5) & (y >= -0.5) & (y < height - 0.5)
    xy = np.stack([x, y], axis=-1)  # (2, 21, 2) px

    parts: list[tuple[np.ndarray, ...]] = []
    if style.draw_bones:
        bone_ok = valid[:, _BONE_PARENT] & valid[:, _BONE_CHILD]  # (2, 20)
        hand, bone = np.nonzero(bone_ok)
        p, c = _BONE_PARENT[bone], _BONE_CHILD[bone]
        d_p, d_c = d[hand, p], d[hand, c]
        parts.append((np.zeros(len(hand), np.int64), hand, bone, np.maximum(d_p, d_c),
                      xy[hand, p], xy[hand, c], style.bone_width_px(focal, d_p),
                      style.bone_width_px(focal, d_c), _COLOURS[hand, c]))
    if style.draw_joints:
        hand, k = np.nonzero(inside)
        radius = style.joint_radius_px(focal, d[hand, k])
        parts.append((np.ones(len(hand), np.int64), hand, k, d[hand, k], xy[hand, k], xy[hand, k],
                      radius, radius, _COLOURS[hand, k]))
    if not parts:
        none, none2 = np.zeros(0), np.zeros((0, 2))
        return DrawList(none.astype(np.int64), none.astype(np.int64), none.astype(np.int64), none,
                        none2, none2, none, none, np.zeros((0, 3), np.uint8))
    cols = [np.concatenate(arrays) for arrays in zip(*parts)]
    kind, depth_key = cols[0], cols[3]
    order = np.lexsort((kind, -depth_key))  # far first; bones before joints on equal depth
    return DrawList(*(c[order] for c in cols))


def draw_overlay(image: np.ndarray, keypoints: np.ndarray, intrinsics: Intrinsics,
                 style: OverlayStyle = OverlayStyle()) -> np.ndarray:
    """Draw one frame's two-hand skeleton onto a copy of ``image``.

    image: (H, W, 3) uint8 RGB, described by ``intrinsics`` (width W, height H).
    keypoints: (2, 21, 4) ``(u, v, d, valid)`` normalised to this image (``x = u * W``), metres.
    Returns (H, W, 3) uint8 RGB; the input is not modified.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
    if (intrinsics.width, intrinsics.height) != (image.shape[1], image.shape[0]):
        raise ValueError(f"intrinsics are for {intrinsics.width}x{intrinsics.height}, image is "
                         f"{image.shape[1]}x{image.shape[0]}")
    out = np.array(image, dtype=np.uint8, order="C", copy=True)
    plan = plan_overlay(keypoints, intrinsics, style)
    if len(plan.kind) == 0:
        return out
    quads, visible = bone_quads(plan.start, plan.end, plan.size_start, plan.size_end,
                                out.shape[1], out.shape[0])
    quads_fixed = np.rint(quads * _ONE).astype(np.int32)  # (N, 4, 2)
    centres = np.rint(plan.start * _ONE).astype(np.int64).tolist()
    radii = np.rint(plan.size_start * _ONE).astype(np.int64).tolist()
    colours = plan.colour.tolist()
    for i, kind in enumerate(plan.kind.tolist()):
        if kind == 1:
            cv2.circle(out, centres[i], radii[i], colours[i], thickness=-1, lineType=cv2.LINE_AA,
                       shift=_SHIFT)
        elif visible[i]:
            cv2.fillConvexPoly(out, quads_fixed[i], colours[i], lineType=cv2.LINE_AA, shift=_SHIFT)
    return out


def bone_quads(start: np.ndarray, end: np.ndarray, width_start: np.ndarray, width_end: np.ndarray,
               image_width: int, image_height: int) -> tuple[np.ndarray, np.ndarray]:
    """Bones as tapered quads with their centre lines clipped to the image (plus a margin).

    start, end: (N, 2) pixels; width_start, width_end: (N,) pixels at each end.
    Returns corners (N, 4, 2) float64 pixels and visible (N,) bool (False: nothing left after
    clipping, or no length).
    """
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    width_start = np.asarray(width_start, dtype=np.float64)
    width_end = np.asarray(width_end, dtype=np.float64)
    t0, t1, kept = clip_segments(start, end, image_width, image_height,
                                 margin=np.maximum(width_start, width_end) + 2.0)
    delta = end - start  # (N, 2)
    length = np.hypot(delta[:, 0], delta[:, 1])
    visible = kept & (length > 1e-6) & (t1 - t0 > 1e-9)
    normal = np.stack([-delta[:, 1], delta[:, 0]], axis=-1) / np.where(length > 1e-6, length, 1.0)[:, None]
    a = start + t0[:, None] * delta
    b = start + t1[:, None] * delta
    half_a = (0.5 * (width_start + t0 * (width_end - width_start)))[:, None] * normal
    half_b = (0.5 * (width_start + t1 * (width_end - width_start)))[:, None] * normal
    corners = np.stack([a + half_a, b + half_b, b - half_b, a - half_a], axis=1)
    return np.where(visible[:, None, None], corners, 0.0), visible


def clip_segments(start: np.ndarray, end: np.ndarray, width: int, height: int,
                  margin: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clip segments start -> end ((N, 2) pixels) to the image rectangle grown by ``margin``
    pixels ((N,) or scalar), Liang-Barsky. Returns t0, t1 (N,): the kept parameter range within
    [0, 1] along each segment, and kept (N,) bool (False: the segment misses the rectangle).

    OpenCV clips shapes itself, but only after converting to 32-bit fixed point; clipping first
    keeps far out-of-frame endpoints (tiny depths) from overflowing.
    """
    start = np.asarray(start, dtype=np.float64)
    delta = np.asarray(end, dtype=np.float64) - start
    margin = np.broadcast_to(np.asarray(margin, dtype=np.float64), start.shape[:1])
    lo = -0.5 - margin[:, None]  # (N, 1)
    hi = np.array([width - 0.5, height - 0.5]) + margin[:, None]  # (N, 2)
    t0 = np.zeros(len(start))
    t1 = np.ones(len(start))
    kept = np.ones(len(start), dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis in range(2):
            p, d = start[:, axis], delta[:, axis]
            lo_a, hi_a = lo[:, 0], hi[:, axis]
            flat = d == 0.0
            kept &= ~flat | ((lo_a <= p) & (p <= hi_a))
            ta, tb = (lo_a - p) / d, (hi_a - p) / d
            t0 = np.where(flat, t0, np.maximum(t0, np.minimum(ta, tb)))
            t1 = np.where(flat, t1, np.minimum(t1, np.maximum(ta, tb)))
    kept &= t0 <= t1
    return t0, t1, kept


def render_overlay_frames(frames: Iterable[np.ndarray], keypoints: Iterable[np.ndarray],
                          intrinsics: Intrinsics, transform: FrameTransform,
                          style: OverlayStyle = OverlayStyle()) -> Iterator[np.ndarray]:
    """Stream overlays: stored frames (H, W, 3) uint8 and their (2, 21, 4) keypoints (stored-frame
    u, v; metres) -> (height, width, 3) uint8 overlays at the transform's output size.

    ``intrinsics`` are those of the stored frames. Stops at the shorter of the two inputs.
    """
    out_intrinsics = transform.intrinsics(intrinsics)
    for frame, kp in zip(frames, keypoints):
        yield draw_overlay(transform.image(frame), transform.keypoints(kp), out_intrinsics, style)
