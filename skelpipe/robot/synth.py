"""Synthetic bimanual recordings for tests, the demo and the benchmark (real files, rosbags writers).

Writes a ROS 2 MCAP / rosbag2 sqlite3 / ROS 1 bag with: arm and hand joint states (two topics,
100 Hz, smooth sinusoids inside the joint limits, small log latency), a camera (``CompressedImage``
JPEG or ``Image`` rgb8) at 30 Hz with jittered header stamps and dropped frames, its CameraInfo,
and ``/tf_static`` with the camera's pose ``T_base_camera``. The camera sees both hands.
:class:`SynthTruth` returns what was written so tests can recompute the keypoints independently.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..camera import Intrinsics, invert_transform, look_at
from .embodiment import Embodiment, load_embodiment

NS = 1_000_000_000
FR3_HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


@dataclass(frozen=True)
class SynthSpec:
    """What to generate. Times in seconds; sizes in pixels.

    fmt: "ros2_mcap", "ros2_sqlite3" or "ros1". drop_frames: camera frame indices not written.
    gap: (start_s, length_s) during which no joint states are written (frames there get dropped).
    header_clock: "normal"; "zero" (all header stamps 0); "sim" (stamps start at 100 s).
    nan_frames: camera-time windows (start_s, end_s) in which joint states carry NaN.
    commands: also write ``/arm/joint_command`` + ``/hand/joint_command`` (JointState), leading the
    state by ``command_lead_s``. tf_dynamic: publish base -> camera_link on ``/tf`` at 50 Hz (stamped)
    instead of ``/tf_static`` (the pose itself stays constant).
    """

    embodiment: str = "fr3_xhand"
    fmt: str = "ros2_mcap"
    duration_s: float = 2.0
    fps: int = 30
    joint_rate_hz: float = 100.0
    width: int = 320
    height: int = 240
    compressed: bool = True
    jpeg_quality: int = 90
    stamp_jitter_s: float = 0.002
    log_latency_s: float = 0.003
    drop_frames: tuple[int, ...] = (5, 17)
    gap: tuple[float, float] | None = None
    header_clock: str = "normal"
    nan_frames: tuple[tuple[float, float], ...] = ()
    distortion: tuple[float, ...] = (0.05, -0.02, 0.001, -0.001, 0.0)
    camera_eye: tuple[float, float, float] = (1.25, 0.0, 0.85)
    camera_target: tuple[float, float, float] = (0.35, 0.0, 0.40)
    commands: bool = False
    command_lead_s: float = 0.05
    tf_dynamic: bool = False
    t0_s: float = 1_700_000_000.0
    seed: int = 0


@dataclass
class SynthTruth:
    """Ground truth of a synthetic recording.

    joint_names: recorded names per topic. camera_stamps_ns: header stamps of written frames (int64).
    intrinsics (source frames), T_base_camera (4, 4).
    """

    path: Path
    spec: SynthSpec
    intrinsics: Intrinsics
    T_base_camera: np.ndarray
    joint_topics: dict[str, list[str]]
    camera_stamps_ns: np.ndarray
    camera_log_ns: np.ndarray
    joint_samples: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


def _limits(emb: Embodiment) -> dict[str, tuple[float, float]]:
    """Recorded joint name -> (lower, upper) radians from the URDFs."""
    import xml.etree.ElementTree as ET

    out = {}
    parts = [(a.urdf, a.recorded_prefix) for a in emb.arms.values()]
    parts += [(h.urdf, h.recorded_prefix) for h in emb.hands.values()]
    for urdf, prefix in parts:
        for j in ET.parse(urdf).getroot().findall("joint"):
            lim = j.find("limit")
            if lim is not None and j.get("type") in ("revolute", "prismatic"):
                out[prefix + j.get("name")] = (float(lim.get("lower", -3)), float(lim.get("upper", 3)))
    return out


def joint_trajectory(names: list[str], limits: dict[str, tuple[float, float]], t_s: np.ndarray,
                     seed: int = 0) -> np.ndarray:
    """Smooth in-limit joint values: (len(t_s), len(names)) radians. FR3 joints move around home."""
    rng = np.random.default_rng(seed)
    out = np.empty((len(t_s), len(names)))
    for i, n in enumerate(names):
        lo, hi = limits.get(n, (-1.0, 1.0))
        freq = rng.uniform(0.15, 0.5)
        phase = rng.uniform(0, 2 * np.pi)
        if "fr3_joint" in n:
            centre = FR3_HOME[int(n[-1]) - 1]
            amp = 0.12
        else:
            centre, amp = 0.5 * (lo + hi), 0.35 * (hi - lo)
        out[:, i] = np.clip(centre + amp * np.sin(2 * np.pi * freq * t_s + phase), lo, hi)
    return out


def camera_for(spec: SynthSpec) -> tuple[Intrinsics, np.ndarray]:
    """Source intrinsics (60 deg horizontal FOV + distortion) and ``T_base_camera``."""
    base = Intrinsics.from_fov(spec.width, spec.height, 60.0)
    intr = Intrinsics(base.fx, base.fy, base.cx + 1.5, base.cy - 2.0, spec.width, spec.height,
                      tuple(spec.distortion))
    return intr, look_at(spec.camera_eye, spec.camera_target)


class Messages:
    """Builds ROS messages for one typestore (ROS 1 or ROS 2 field names)."""

    def __init__(self, ros1: bool):
        from rosbags.typesys import Stores, get_typestore

        from .bags import ros1_typestore

        self.ros1 = ros1
        self.ts = ros1_typestore() if ros1 else get_typestore(Stores.ROS2_HUMBLE)
        self.T = self.ts.types
        self.seq = 0

    def serialize(self, msg, msgtype: str) -> bytes:
        return self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)

    def header(self, stamp_ns: int, frame: str):
        Time = self.T["builtin_interfaces/msg/Time"]
        stamp = Time(sec=int(stamp_ns // NS), nanosec=int(stamp_ns % NS))
        if self.ros1:
            self.seq += 1
            return self.T["std_msgs/msg/Header"](seq=self.seq, stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def joint_state(self, stamp_ns: int, names: list[str], q: np.ndarray):
        return self.T["sensor_msgs/msg/JointState"](
            header=self.header(stamp_ns, ""), name=list(names), position=np.asarray(q, dtype=np.float64),
            velocity=np.zeros(0), effort=np.zeros(0))

    def compressed(self, stamp_ns: int, jpeg: bytes):
        return self.T["sensor_msgs/msg/CompressedImage"](
            header=self.header(stamp_ns, "camera_color_optical_frame"), format="jpeg",
            data=np.frombuffer(jpeg, dtype=np.uint8))

    def image(self, stamp_ns: int, rgb: np.ndarray):
        h, w = rgb.shape[:2]
        return self.T["sensor_msgs/msg/Image"](
            header=self.header(stamp_ns, "camera_color_optical_frame"), height=h, width=w, encoding="rgb8",
            is_bigendian=0, step=w * 3, data=np.ascontiguousarray(rgb).reshape(-1))

    def camera_info(self, stamp_ns: int, intr: Intrinsics):
        RoI = self.T["sensor_msgs/msg/RegionOfInterest"]
        roi = RoI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        K = intr.K.reshape(-1)
        P = np.concatenate([intr.K, np.zeros((3, 1))], axis=1).reshape(-1)
        fields = dict(header=self.header(stamp_ns, "camera_color_optical_frame"), height=intr.height,
                      width=intr.width, distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi)
        arrays = {"d": np.asarray(intr.dist_array[:5]), "k": K, "r": np.eye(3).reshape(-1), "p": P}
        for k, v in arrays.items():
            fields[k.upper() if self.ros1 else k] = v
        return self.T["sensor_msgs/msg/CameraInfo"](**fields)

    def tf(self, stamp_ns: int, parent: str, child: str, T: np.ndarray):
        from scipy.spatial.transform import Rotation

        qx, qy, qz, qw = Rotation.from_matrix(T[:3, :3]).as_quat()
        g = self.T
        tr = g["geometry_msgs/msg/Transform"](
            translation=g["geometry_msgs/msg/Vector3"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
            rotation=g["geometry_msgs/msg/Quaternion"](x=float(qx), y=float(qy), z=float(qz), w=float(qw)))
        ts = g["geometry_msgs/msg/TransformStamped"](header=self.header(stamp_ns, parent), child_frame_id=child,
                                                     transform=tr)
        return g["tf2_msgs/msg/TFMessage"](transforms=[ts])


def _render(frame: int, width: int, height: int, points_px: np.ndarray | None) -> np.ndarray:
    """A recognisable test picture: gradient background, frame counter, projected keypoint dots."""
    y, x = np.mgrid[0:height, 0:width]
    img = np.stack([(x * 255 // max(width - 1, 1)), (y * 255 // max(height - 1, 1)),
                    np.full_like(x, (frame * 7) % 256)], axis=-1).astype(np.uint8)
    img = (img // 2 + 40).astype(np.uint8)
    if points_px is not None:
        for px, py in points_px:
            if np.isfinite(px) and np.isfinite(py):
                cv2.circle(img, (int(round(px)), int(round(py))), 2, (255, 255, 255), -1)
    cv2.putText(img, f"{frame:05d}", (4, height - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 0), 1)
    return img


def write_synthetic_bag(path: str | Path, spec: SynthSpec = SynthSpec(), emb: Embodiment | None = None) -> SynthTruth:
    """Write the recording described by ``spec`` to ``path`` (a folder for rosbag2 formats; for
    ``ros2_mcap`` the ``.mcap`` file inside it is what :func:`SynthTruth.path` names)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    from .rig import RigModel

    path = Path(path)
    emb = emb or load_embodiment(spec.embodiment)
    rng = np.random.default_rng(spec.seed)
    limits = _limits(emb)
    intr, T_base_camera = camera_for(spec)

    # joint topics: arms on the first topic, hands on the second (if configured)
    arm_names = [n for s in emb.sides() for n in emb.arms[s].recorded_names()]
    hand_names = [n for s in emb.sides() if s in emb.hands for n in emb.hands[s].recorded_names()]
    topics = list(emb.joint_state_topics)
    joint_topics = {topics[0]: arm_names + (hand_names if len(topics) == 1 else [])}
    if len(topics) > 1 and hand_names:
        joint_topics[topics[1]] = hand_names

    t0 = int(spec.t0_s * NS)
    period = 1.0 / spec.joint_rate_hz
    events: list[tuple[int, int, str, object]] = []  # (log_ns, order, kind, payload)
    samples: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for k, (topic, names) in enumerate(joint_topics.items()):
        # a 20 ms lead-in so the first camera frame is bracketed; second topic phase-shifted
        t_rel = np.arange(-0.02 + k * period / 3, spec.duration_s + 0.03, period)
        if spec.gap is not None:
            t_rel = t_rel[(t_rel < spec.gap[0]) | (t_rel >= spec.gap[0] + spec.gap[1])]
        q = joint_trajectory(names, limits, t_rel, seed=spec.seed + k)
        for a, b in spec.nan_frames:
            q[(t_rel >= a) & (t_rel < b), 0] = np.nan
        stamps = t0 + np.round(t_rel * NS).astype(np.int64)
        samples[topic] = (stamps, q)
        for i, s in enumerate(stamps):
            log = int(s + spec.log_latency_s * NS + rng.integers(0, 1_000_000))
            events.append((log, 1, "joint", (topic, i)))
        if spec.commands:
            ctopic = topic.replace("joint_states", "joint_command")
            cq = joint_trajectory(names, limits, t_rel + spec.command_lead_s, seed=spec.seed + k)
            for i, s in enumerate(stamps):
                log = int(s + spec.log_latency_s * NS)
                events.append((log, 2, "command", (ctopic, names, int(s), cq[i])))

    n_frames = int(round(spec.duration_s * spec.fps))
    nominal = t0 + (np.arange(n_frames) * NS // spec.fps).astype(np.int64)
    jitter = rng.uniform(-spec.stamp_jitter_s, spec.stamp_jitter_s, n_frames) * NS
    cam_stamps = nominal + jitter.astype(np.int64)
    keep = np.array([i not in set(spec.drop_frames) for i in range(n_frames)])
    cam_log = cam_stamps + int(0.012 * NS)

    # keypoint dots for the picture (the rig model; images do not enter any keypoint check)
    rig = RigModel(emb)
    order = emb.recorded_joint_names()
    state = np.empty((n_frames, len(order)))
    for topic, (stamps, q) in samples.items():
        for j, name in enumerate(joint_topics[topic]):
            state[:, order.index(name)] = np.interp(cam_stamps, stamps, np.nan_to_num(q[:, j]))
    pts = rig.forward(state).keypoints_base.reshape(n_frames, -1, 3)
    T_cam_base = invert_transform(T_base_camera)
    from ..camera import project_points, transform_points

    px = [project_points(transform_points(T_cam_base, p), intr)[:, :2] for p in pts]

    for i in np.flatnonzero(keep):
        events.append((int(cam_log[i]), 0, "image", i))
    for i in range(0, n_frames, max(1, spec.fps // 2)):  # CameraInfo at 2 Hz, first before any image
        events.append((int(cam_log[i]) - 1000, -1, "info", int(cam_stamps[i])))
    events.sort(key=lambda e: (e[0], e[1]))

    def header_stamp(ns: int) -> int:
        if spec.header_clock == "zero":
            return 0
        if spec.header_clock == "sim":
            return ns - t0 + 100 * NS
        return ns

    fmt = spec.fmt
    ros1 = fmt == "ros1"
    m = Messages(ros1)
    image_type = "sensor_msgs/msg/CompressedImage" if spec.compressed else "sensor_msgs/msg/Image"
    image_topic = emb.camera.image_topic if spec.compressed else emb.camera.image_topic.replace("/compressed", "")
    if ros1:
        path.parent.mkdir(parents=True, exist_ok=True)
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "ros2_mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    writer.open()
    try:
        def conn(topic: str, msgtype: str):
            return writer.add_connection(topic, msgtype, typestore=m.ts)

        c_img = conn(image_topic, image_type)
        c_info = conn(emb.camera.info_topic or "/camera/color/camera_info", "sensor_msgs/msg/CameraInfo")
        c_joint = {t: conn(t, "sensor_msgs/msg/JointState") for t in joint_topics}
        c_cmd = {}
        if spec.commands:
            c_cmd = {t.replace("joint_states", "joint_command"): conn(t.replace("joint_states", "joint_command"),
                                                                      "sensor_msgs/msg/JointState")
                     for t in joint_topics}
        c_tf_static = conn(emb.tf_static_topics[0], "tf2_msgs/msg/TFMessage")
        tf_parent, tf_child = emb.camera.extrinsics_tf or (emb.base_frame, "camera_color_optical_frame")
        # static TF: base -> camera_link -> optical frame (two edges, so a lookup composes them)
        T_base_link = T_base_camera @ np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]]).T
        T_link_optical = invert_transform(T_base_link) @ T_base_camera
        first_log = events[0][0] - 1000
        static_edges = [("camera_link", tf_child, T_link_optical)]
        if spec.tf_dynamic:
            c_tf = conn(emb.tf_topics[0], "tf2_msgs/msg/TFMessage")
            for t_rel in np.arange(-0.04, spec.duration_s + 0.05, 0.02):
                stamp = t0 + int(round(t_rel * NS))
                events.append((stamp + 1000, 3, "tf", (c_tf, stamp, tf_parent, "camera_link", T_base_link)))
            events.sort(key=lambda e: (e[0], e[1]))
            first_log = min(first_log, events[0][0] - 1000)
        else:
            static_edges.insert(0, (tf_parent, "camera_link", T_base_link))
        for parent, child, T in static_edges:
            writer.write(c_tf_static, first_log, m.serialize(m.tf(header_stamp(t0), parent, child, T),
                                                               "tf2_msgs/msg/TFMessage"))
        for log, _, kind, payload in events:
            if kind == "joint":
                topic, i = payload
                stamps, q = samples[topic]
                msg = m.joint_state(header_stamp(int(stamps[i])), joint_topics[topic], q[i])
                writer.write(c_joint[topic], log, m.serialize(msg, "sensor_msgs/msg/JointState"))
            elif kind == "command":
                ctopic, names, stamp, cq = payload
                msg = m.joint_state(header_stamp(stamp), names, cq)
                writer.write(c_cmd[ctopic], log, m.serialize(msg, "sensor_msgs/msg/JointState"))
            elif kind == "tf":
                c_tf, stamp, parent, child, T = payload
                writer.write(c_tf, log, m.serialize(m.tf(header_stamp(stamp), parent, child, T),
                                                    "tf2_msgs/msg/TFMessage"))
            elif kind == "info":
                msg = m.camera_info(header_stamp(payload), intr)
                writer.write(c_info, log, m.serialize(msg, "sensor_msgs/msg/CameraInfo"))
            else:
                i = payload
                rgb = _render(i, spec.width, spec.height, px[i])
                stamp = header_stamp(int(cam_stamps[i]))
                if spec.compressed:
                    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                                            [cv2.IMWRITE_JPEG_QUALITY, spec.jpeg_quality])
                    msg = m.compressed(stamp, jpeg.tobytes())
                else:
                    msg = m.image(stamp, rgb)
                writer.write(c_img, log, m.serialize(msg, image_type))
    finally:
        writer.close()
    out_path = path
    if fmt == "ros2_mcap":
        out_path = next(path.glob("*.mcap"))
    return SynthTruth(out_path, spec, intr, T_base_camera, joint_topics, cam_stamps[keep], cam_log[keep], samples)
