"""Independent reference computations for the robot tests: yourdfpy FK + cv2.projectPoints.

Nothing here uses skelpipe's kinematics or projection code; it reads the embodiment config only
for its data (URDF paths, mounts, joint names, the keypoint table).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import yourdfpy

REPO = Path(__file__).resolve().parents[2]
SHARED_DATA = REPO.parent / "shared" / "data"


@lru_cache(maxsize=16)
def load_urdf(path: str) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(path, load_meshes=False, build_scene_graph=True)


def reference_keypoints_base(emb, q_by_name: dict[str, float]) -> np.ndarray:
    """(2, 21, 3) metres in the rig base frame for one frame of recorded joint values (NaN missing)."""
    out = np.full((2, 21, 3), np.nan)
    for h, side in enumerate(("left", "right")):
        if side not in emb.arms or side not in emb.hands:
            continue
        arm, hand = emb.arms[side], emb.hands[side]
        ua = load_urdf(str(arm.urdf))
        ua.update_cfg({j: q_by_name[arm.recorded_prefix + j] for j in arm.joint_names})
        T_root = arm.base_pose @ ua.get_transform(arm.flange_link, ua.base_link) @ hand.mount
        uh = load_urdf(str(hand.urdf))
        # yourdfpy applies <mimic> itself: give it the actuated joints only
        uh.update_cfg({j: q_by_name[hand.recorded_prefix + j] for j in hand.joint_names})
        def pos(link: str) -> np.ndarray:
            return (T_root @ uh.get_transform(link, hand.root_link))[:3, 3]
        for k, src in enumerate(hand.keypoints):
            if src.kind == "link":
                T = T_root @ uh.get_transform(src.link, hand.root_link)
                out[h, k] = T[:3, 3] + T[:3, :3] @ np.asarray(src.offset)
            elif src.kind == "lerp":
                a, b = pos(src.link), pos(src.link_b)
                out[h, k] = a + src.fraction * (b - a)
    return out


def reference_ee(emb, q_by_name: dict[str, float], side: str) -> np.ndarray:
    """(4, 4) T_base_handroot of ``side`` by yourdfpy."""
    arm, hand = emb.arms[side], emb.hands[side]
    ua = load_urdf(str(arm.urdf))
    ua.update_cfg({j: q_by_name[arm.recorded_prefix + j] for j in arm.joint_names})
    return arm.base_pose @ ua.get_transform(arm.flange_link, ua.base_link) @ hand.mount


def cv_project(points_base: np.ndarray, T_base_camera: np.ndarray, K: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) base-frame points -> ((N, 2) pixels by cv2.projectPoints, (N,) depth metres)."""
    T_cam_base = np.linalg.inv(T_base_camera)
    R, t = T_cam_base[:3, :3], T_cam_base[:3, 3]
    rvec, _ = cv2.Rodrigues(R)
    px, _ = cv2.projectPoints(points_base.reshape(-1, 1, 3).astype(np.float64), rvec, t, K, dist)
    depth = (points_base @ R.T + t)[:, 2]
    return px.reshape(-1, 2), depth


def joints_at(truth, stamp_ns: int) -> dict[str, float]:
    """Recorded joint values linearly interpolated at a camera stamp (np.interp per joint)."""
    q = {}
    for topic, names in truth.joint_topics.items():
        stamps, values = truth.joint_samples[topic]
        for j, n in enumerate(names):
            q[n] = float(np.interp(stamp_ns, stamps.astype(np.float64), values[:, j]))
    return q
