"""The kinematic simulator: the hand goes where the executed action puts it; the block follows a
grasp and rests on what is below it when released. Pure numpy on small dataclasses.

Grasp predicate (:func:`closing_grasp`): the closing hand encloses the block. The thumb tip and
the finger point (the mean of the index and middle tips) lie on opposite sides of the block's
centre along their axis, the line through them passes within ``tol_m`` of the block, the gap
between them has closed to the block's width along that axis plus ``tol_m`` on each side, and the
hand is closing (closure >= ``min_closure``). Closing fingers push the block to the middle of the
gap, as a real hand does, so the block slides horizontally along the axis to the middle and is
attached rigidly to the hand there. It stays held while both tips stay within ``RELEASE_TOL_M``
of its surface (:func:`is_holding`); when the hand opens it is released and drops onto the pad,
a distractor, a platform or the table under its centre, keeping its yaw.

Collision (:data:`PENETRATION_M`): a held block pushed more than that into what is under it (the
table, the pad, a platform, another block) is knocked out of the hand; it settles where it is and
the episode can no longer succeed. This is what makes a place at the wrong height fail.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .hands import INDEX_TIP, MIDDLE_TIP, THUMB_TIP
from .world import Box, Scene

LIFT_M = 0.03          # "lifted": block bottom this far above its support
REACH_M = 0.03         # "reached": grasp centre this close to the block centre
GRASP_TOL_M = 0.012    # fingertip-to-surface tolerance of the grasp predicate
RELEASE_TOL_M = 0.02   # a held block stays held while the tips stay this close (hysteresis)
PENETRATION_M = 0.02   # a held block pushed this far into its support is knocked out of the hand


@dataclass(frozen=True)
class SimState:
    """One instant. hand_pose: (4, 4) ``T_base_hand``; q: (n,) hand joints; closure: [0, 1] how far
    the hand is closed (from q); keypoints: (21, 3) metres; block: the block's current box;
    held: whether it is attached; T_hand_block: (4, 4) the grasp (valid while held); t: step index."""

    hand_pose: np.ndarray
    q: np.ndarray
    closure: float
    keypoints: np.ndarray
    block: Box
    held: bool = False
    T_hand_block: np.ndarray | None = None
    t: int = 0
    was_grasped: bool = False
    was_lifted: bool = False
    collided: bool = False


def box_distance(points: np.ndarray, box: Box) -> np.ndarray:
    """(N, 3) -> (N,) metres from each point to the box surface, 0 inside."""
    T = box.pose()
    local = (np.asarray(points) - T[:3, 3]) @ T[:3, :3]
    excess = np.abs(local) - np.asarray(box.size) / 2
    return np.linalg.norm(np.maximum(excess, 0.0), axis=-1)


def extent_along(box: Box, axis: np.ndarray) -> float:
    """The box's width (metres) along the unit vector ``axis`` (base frame)."""
    R = box.pose()[:3, :3]
    return float(np.abs(R.T @ np.asarray(axis, float)) @ np.asarray(box.size))


def closing_grasp(keypoints: np.ndarray, closure: float, block: Box, tol_m: float = GRASP_TOL_M,
                  min_closure: float = 0.3) -> Box | None:
    """The block as the closing hand leaves it (centred in the gap) if (21, 3) keypoints grasp it,
    else None (see the module docstring)."""
    if closure < min_closure:
        return None
    thumb = keypoints[THUMB_TIP]
    fingers = 0.5 * (keypoints[INDEX_TIP] + keypoints[MIDDLE_TIP])
    gap = float(np.linalg.norm(fingers - thumb))
    if gap < 1e-6:
        return None
    axis = (fingers - thumb) / gap
    centre = np.asarray(block.centre, float)
    along = float(np.dot(centre - thumb, axis))
    nearest = thumb + along * axis                                   # the axis point nearest the centre
    if not 0.0 < along < gap or box_distance(nearest[None], block)[0] > tol_m:
        return None
    if gap > extent_along(block, axis) + 2 * tol_m:
        return None
    flat = np.array([axis[0], axis[1], 0.0])
    if np.linalg.norm(flat) < 1e-6:
        return block
    flat /= np.linalg.norm(flat)
    slide = (gap / 2 - along) * float(np.dot(axis, flat))            # along the axis, kept on its support
    return replace(block, centre=tuple(float(v) for v in centre + slide * flat))


def is_holding(keypoints: np.ndarray, closure: float, block: Box, tol_m: float = RELEASE_TOL_M,
               min_closure: float = 0.2) -> bool:
    """The hold test of a held block: both tips within ``tol_m`` of its surface (inside counts as
    0, so squeezing does not drop it) and the hand still closing."""
    thumb = keypoints[THUMB_TIP]
    fingers = 0.5 * (keypoints[INDEX_TIP] + keypoints[MIDDLE_TIP])
    return bool(closure >= min_closure and (box_distance(np.stack([thumb, fingers]), block) <= tol_m).all())


def support_height(xy: np.ndarray, scene: Scene) -> float:
    """Top of whatever is under the point ``xy`` (pad, distractor, platform or table at 0), metres."""
    top = 0.0
    for box in (scene.pad,) + tuple(scene.distractors) + tuple(scene.platforms):
        T = box.pose()
        local = (np.array([xy[0], xy[1], 0.0]) - T[:3, 3]) @ T[:3, :3]
        if (np.abs(local[:2]) <= np.asarray(box.size[:2]) / 2).all():
            top = max(top, box.centre[2] + box.size[2] / 2)
    return top


def settle(block: Box, scene: Scene) -> Box:
    """The block dropped upright onto its support (keeps x, y and the yaw of its current pose)."""
    return replace(block, centre=(block.centre[0], block.centre[1],
                                  support_height(np.asarray(block.centre[:2]), scene) + block.size[2] / 2))


def _yaw_of(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def step(state: SimState, scene: Scene, hand_pose: np.ndarray, q: np.ndarray, closure: float,
         keypoints: np.ndarray) -> SimState:
    """Execute one action: the hand moves to ``hand_pose`` with joints ``q`` (``keypoints`` its FK),
    then grasp / release are decided and the block follows or settles."""
    block, held, T_hb, collided = state.block, state.held, state.T_hand_block, state.collided
    if held:
        T_b = hand_pose @ T_hb
        block = replace(block, centre=tuple(float(v) for v in T_b[:3, 3]), yaw=_yaw_of(T_b[:3, :3]))
        pushed_in = block.centre[2] - block.size[2] / 2 < support_height(np.asarray(block.centre[:2]), scene) - PENETRATION_M
        collided = collided or pushed_in
        if pushed_in or not is_holding(keypoints, closure, block):
            held, T_hb = False, None
            block = settle(block, scene)
    elif (grasped := closing_grasp(keypoints, closure, block)) is not None:
        held, block = True, grasped
        T_hb = np.linalg.inv(hand_pose) @ block.pose()
    lifted = held and block.centre[2] - block.size[2] / 2 >= support_height(np.asarray(block.centre[:2]), scene) + LIFT_M
    return SimState(np.asarray(hand_pose), np.asarray(q), float(closure), np.asarray(keypoints), block, held, T_hb,
                    state.t + 1, state.was_grasped or held, state.was_lifted or lifted, collided)


# ---- task predicates -----------------------------------------------------------------------------

STAGES = ("reached", "grasped", "lifted", "placed")


def on_pad(block: Box, scene: Scene, tol_m: float = 0.0) -> bool:
    """Block centre over the pad (inside its footprint shrunk by half the block) and resting on it."""
    T = scene.pad.pose()
    local = (np.asarray(block.centre) - T[:3, 3]) @ T[:3, :3]
    inside = (np.abs(local[:2]) <= (np.asarray(scene.pad.size[:2]) - block.size[0]) / 2 + tol_m).all()
    resting = abs(block.centre[2] - (scene.pad.centre[2] + scene.pad.size[2] / 2 + block.size[2] / 2)) < 1e-6
    return bool(inside and resting)


def stages_reached(state: SimState, scene: Scene, ever_reached: bool = False) -> dict[str, bool]:
    """Progress stages so far (PSR): reached (grasp centre within REACH_M of the block, ever),
    grasped (ever), lifted (ever held LIFT_M above its support), placed (pick_place: resting on the
    pad and released)."""
    from .hands import grasp_centre

    near = float(np.linalg.norm(grasp_centre(state.keypoints) - np.asarray(state.block.centre))) <= REACH_M
    placed = (scene.task == "pick_place" and not state.held and state.was_lifted and not state.collided
              and on_pad(state.block, scene))
    return {"reached": ever_reached or near or state.was_grasped, "grasped": state.was_grasped,
            "lifted": state.was_lifted, "placed": placed}


def task_stages(task: str) -> tuple[str, ...]:
    """The stages that count for a task's PSR."""
    return STAGES if task == "pick_place" else STAGES[:3]


def is_success(state: SimState, scene: Scene) -> bool:
    """reach_grasp: the block is held and lifted. pick_place: released, resting on the pad. Never
    after a collision."""
    if state.collided:
        return False
    if scene.task == "reach_grasp":
        support = support_height(np.asarray(state.block.centre[:2]), scene)
        return bool(state.held and state.block.centre[2] - state.block.size[2] / 2 >= support + LIFT_M)
    return bool(not state.held and state.was_lifted and on_pad(state.block, scene))
