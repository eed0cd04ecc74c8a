"""Robot demonstrations as ROS 2 MCAP bags: a scripted plan, IK to joints, the simulated block,
frames rendered with the robot drawn in them.

Topics (the embodiment's): arm joints and hand joints as ``sensor_msgs/JointState`` at
``JOINT_RATE_FACTOR`` x the camera rate (linear interpolation between control steps, one sample
before the first and after the last frame so every frame is bracketed), ``CompressedImage``
JPEG frames at the control rate, ``CameraInfo`` at 2 Hz and ``/tf_static`` base -> optical frame.
Messages are built with :class:`skelpipe.robot.synth.Messages` (the same code as the synthetic test
bags), written with the rosbags MCAP writer to a temporary folder that is renamed when complete.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..robot.synth import NS, Messages
from .episode import EpisodeTrace, robot_frames, simulate_plan
from .robot import WorldRobot
from .script import Planner
from .world import Rig, Scene

JOINT_RATE_FACTOR = 3
T0_S = 1_700_000_000.0
JPEG_QUALITY = 92


@dataclass
class RobotDemo:
    """A robot demo: the trace (plan, block, success), state rows (T, n_state) radians, and the
    IK report (max position error metres, max rotation error radians, all reached)."""

    trace: EpisodeTrace
    rows: np.ndarray
    ik_max_pos_err_m: float
    ik_max_rot_err_rad: float
    ik_reached: bool


def plan_robot_demo(robot: WorldRobot, planner: Planner, scene: Scene, rng: np.random.Generator) -> RobotDemo:
    """Script the task for ``scene`` from a jittered start pose and solve the joints by IK; the
    block trajectory comes from simulating the poses the IK actually reaches."""
    start = planner.start_pose(scene)
    start[:3, 3] += rng.uniform(-0.03, 0.03, 3)
    plan = planner.plan(scene, start)
    q_hand = robot.hand.closure_joints(plan.closure)
    rows, ik = robot.states_for(plan.poses, q_hand)
    executed = plan.__class__(robot.acting_pose(rows), plan.closure, plan.phase)
    trace = simulate_plan(scene, robot.hand, executed)
    return RobotDemo(trace, rows, float(ik.pos_err_m.max()), float(ik.rot_err_rad.max()), bool(ik.reached.all()))


def _joint_topics(robot: WorldRobot) -> dict[str, list[int]]:
    """topic -> state columns published there (arms on the first topic, hands on the second)."""
    emb = robot.emb
    topics = list(emb.joint_state_topics)
    arm_cols = [c for s in emb.sides() for c in range(robot.cols[s][0].start, robot.cols[s][0].stop)]
    hand_cols = [c for s in emb.sides() if robot.cols[s][1] is not None
                 for c in range(robot.cols[s][1].start, robot.cols[s][1].stop)]
    if len(topics) == 1:
        return {topics[0]: arm_cols + hand_cols}
    return {topics[0]: arm_cols, topics[1]: hand_cols}


def write_robot_bag(folder: str | Path, robot: WorldRobot, rig: Rig, demo: RobotDemo, fps: int) -> Path:
    """Write ``demo`` as a rosbag2 MCAP folder ``folder``; returns the ``.mcap`` file. Frames are
    rendered and encoded one at a time (memory flat in episode length)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    folder = Path(folder)
    tmp = folder.with_name(folder.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    emb = robot.emb
    names = emb.recorded_joint_names()
    m = Messages(ros1=False)
    T = len(demo.rows)
    t0 = int(T0_S * NS)
    frame_ns = t0 + (np.arange(T) * NS // fps).astype(np.int64)
    # joint samples: JOINT_RATE_FACTOR per frame, from one sample before frame 0 to one after the last
    k = JOINT_RATE_FACTOR
    steps = np.arange(-1, (T - 1) * k + 2) / k  # in frames
    joint_ns = t0 + np.round(steps * NS / fps).astype(np.int64)
    idx = np.arange(T)
    rows = np.stack([np.interp(np.clip(steps, 0, T - 1), idx, demo.rows[:, j]) for j in range(demo.rows.shape[1])], 1)
    writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        conn = {t: writer.add_connection(t, "sensor_msgs/msg/JointState", typestore=m.ts) for t in _joint_topics(robot)}
        c_img = writer.add_connection(emb.camera.image_topic, "sensor_msgs/msg/CompressedImage", typestore=m.ts)
        c_info = writer.add_connection(emb.camera.info_topic or "/camera/color/camera_info",
                                       "sensor_msgs/msg/CameraInfo", typestore=m.ts)
        c_tf = writer.add_connection(emb.tf_static_topics[0], "tf2_msgs/msg/TFMessage", typestore=m.ts)
        parent, child = emb.camera.extrinsics_tf or (emb.base_frame, "camera_color_optical_frame")
        first = int(joint_ns[0]) - 1000
        writer.write(c_tf, first, m.serialize(m.tf(first, parent, child, rig.T_base_camera), "tf2_msgs/msg/TFMessage"))
        events = [(int(s), 1, "joint", i) for i, s in enumerate(joint_ns)]
        events += [(int(s) + 2_000_000, 0, "image", i) for i, s in enumerate(frame_ns)]
        events += [(int(frame_ns[i]) + 1_000_000, -1, "info", i) for i in range(0, T, max(1, fps // 2))]
        events.sort(key=lambda e: (e[0], e[1]))
        frames = robot_frames(rig, robot, demo.trace, demo.rows)
        topic_cols = _joint_topics(robot)
        for log, _, kind, i in events:
            if kind == "joint":
                for topic, cols in topic_cols.items():
                    msg = m.joint_state(int(joint_ns[i]), [names[c] for c in cols], rows[i, cols])
                    writer.write(conn[topic], log, m.serialize(msg, "sensor_msgs/msg/JointState"))
            elif kind == "info":
                writer.write(c_info, log, m.serialize(m.camera_info(int(frame_ns[i]), rig.intrinsics),
                                                      "sensor_msgs/msg/CameraInfo"))
            else:
                rgb = next(frames)
                ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                writer.write(c_img, log, m.serialize(m.compressed(int(frame_ns[i]), jpeg.tobytes()),
                                                     "sensor_msgs/msg/CompressedImage"))
    finally:
        writer.close()
    if folder.exists():
        shutil.rmtree(folder)
    tmp.rename(folder)
    mcaps = sorted(folder.glob("*.mcap"))
    # rosbags names the storage file after the folder it was opened as; keep the final name
    target = folder / f"{folder.name}.mcap"
    if mcaps and mcaps[0] != target:
        mcaps[0].rename(target)
        meta = folder / "metadata.yaml"
        if meta.is_file():
            meta.write_text(meta.read_text().replace(mcaps[0].name, target.name))
    return target
