"""The shared two-hand, 21-keypoint topology (MANO / OpenPose order).

Hand index 0 = left, 1 = right. Keypoint 0 is the wrist; then thumb (CMC, MCP, IP, tip),
index, middle, ring, little (MCP, PIP, DIP, tip each).
"""

from __future__ import annotations

import numpy as np

NUM_HANDS = 2
NUM_KEYPOINTS = 21
HANDS: tuple[str, str] = ("left", "right")
FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")

KEYPOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "little_mcp", "little_pip", "little_dip", "little_tip",
)

#: Parent keypoint of each keypoint (-1 for the wrist); bones are (parent[i], i).
PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19)

#: Bones as (parent, child) keypoint index pairs, 20 of them.
BONES: tuple[tuple[int, int], ...] = tuple((p, i) for i, p in enumerate(PARENTS) if p >= 0)

#: Finger of each keypoint: -1 for the wrist, else an index into FINGERS.
FINGER_OF: tuple[int, ...] = (-1,) + tuple(f for f in range(5) for _ in range(4))

WRIST = 0
FINGERTIPS: tuple[int, ...] = (4, 8, 12, 16, 20)
#: Chain that defines hand length: wrist -> middle MCP -> PIP -> DIP -> tip.
HAND_LENGTH_CHAIN: tuple[int, ...] = (0, 9, 10, 11, 12)

#: RGB colour per finger (thumb..little) and for the wrist, uint8. Same for humans and robots.
FINGER_COLOURS: tuple[tuple[int, int, int], ...] = (
    (255, 64, 64),    # thumb: red
    (255, 200, 0),    # index: yellow
    (64, 220, 64),    # middle: green
    (0, 180, 255),    # ring: sky blue
    (200, 80, 255),   # little: violet
)
WRIST_COLOUR: tuple[int, int, int] = (255, 255, 255)
#: Per-hand tint blended into the finger colours: left towards cool, right towards warm.
HAND_TINTS: tuple[tuple[int, int, int], ...] = ((0, 0, 255), (255, 128, 0))
HAND_TINT_WEIGHT = 0.25


def keypoint_name(hand: int, kp: int) -> str:
    """Dotted name such as ``left.index_tip``."""
    return f"{HANDS[hand]}.{KEYPOINT_NAMES[kp]}"


def all_keypoint_names() -> list[str]:
    """The 42 names in (hand, keypoint) order."""
    return [keypoint_name(h, k) for h in range(NUM_HANDS) for k in range(NUM_KEYPOINTS)]


def keypoint_colour(hand: int, kp: int) -> tuple[int, int, int]:
    """RGB uint8 colour of keypoint ``kp`` of ``hand``: finger colour tinted by hand."""
    f = FINGER_OF[kp]
    base = np.array(WRIST_COLOUR if f < 0 else FINGER_COLOURS[f], dtype=np.float64)
    tint = np.array(HAND_TINTS[hand], dtype=np.float64)
    out = (1.0 - HAND_TINT_WEIGHT) * base + HAND_TINT_WEIGHT * tint
    return tuple(int(round(c)) for c in out)  # type: ignore[return-value]


def bone_colour(hand: int, bone: tuple[int, int]) -> tuple[int, int, int]:
    """A bone takes the colour of its child keypoint."""
    return keypoint_colour(hand, bone[1])


def colour_table() -> np.ndarray:
    """(2, 21, 3) uint8 RGB colours of every keypoint."""
    return np.array([[keypoint_colour(h, k) for k in range(NUM_KEYPOINTS)] for h in range(NUM_HANDS)],
                    dtype=np.uint8)


def hand_length(points: np.ndarray) -> np.ndarray:
    """Pose-invariant hand length: summed bone lengths along wrist->middle MCP->PIP->DIP->tip.

    points: (..., 21, 3) metres (any consistent unit) -> (...,) same unit.
    """
    chain = points[..., HAND_LENGTH_CHAIN, :]
    return np.linalg.norm(np.diff(chain, axis=-2), axis=-1).sum(axis=-1)
