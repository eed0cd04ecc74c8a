"""The 21-keypoint map of a robot hand: link origins (+ offsets), interpolations, missing points."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .embodiment import KeypointSource


def links_needed(sources: Sequence[KeypointSource]) -> list[str]:
    """The distinct link names the map reads, in first-use order."""
    names: list[str] = []
    for s in sources:
        for link in (s.link, s.link_b):
            if link and link not in names:
                names.append(link)
    return names


def map_keypoints(link_poses: Mapping[str, np.ndarray], sources: Sequence[KeypointSource]) -> np.ndarray:
    """Keypoints from link poses.

    link_poses: link -> (B, 4, 4) ``T_frame_link`` (any common frame, metres).
    Returns (B, len(sources), 3) float64 positions in that frame; missing points are NaN.
    """
    batch = next(iter(link_poses.values())).shape[0] if link_poses else 0
    out = np.full((batch, len(sources), 3), np.nan)
    for k, s in enumerate(sources):
        if s.kind == "link":
            T = link_poses[s.link]
            out[:, k] = T[:, :3, 3] + T[:, :3, :3] @ np.asarray(s.offset, dtype=np.float64)
        elif s.kind == "lerp":
            a = link_poses[s.link][:, :3, 3]
            b = link_poses[s.link_b][:, :3, 3]
            out[:, k] = a + s.fraction * (b - a)
    return out


def quality_counts(sources: Sequence[KeypointSource]) -> dict[str, int]:
    """How many keypoints are physical / interpolated / missing."""
    counts = {"physical": 0, "interpolated": 0, "missing": 0}
    for s in sources:
        counts[s.quality] += 1
    return counts
