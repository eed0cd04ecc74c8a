"""One recording -> a stream of synchronised frames (RGB, 2.5-D keypoints, state, action).

Single pass in log-time order with bounded buffers: joint samples, TF and commands go into
time-windowed buffers; camera frames wait (still encoded) until every joint topic has a sample
after their stamp, then are processed in chunks: joint interpolation, batched FK, projection,
image decode, actions. Memory does not grow with the recording length.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..camera import Intrinsics, invert_transform, load_intrinsics, project_points
from ..errors import BadInput
from ..frame_transform import FrameTransform
from ..keypoints import from_uvd, to_flat
from ..skeleton import NUM_HANDS, NUM_KEYPOINTS
from . import sync as S
from .actions import action_names, build_actions
from .bags import Bag, CameraInfo, ImageMessage, JointState, TfMessage, open_bag
from .embodiment import SIDES, Embodiment
from .images import decode_image, stored_frame_transform
from .integrity import damage_error, scan_recording
from .rig import RigModel

PROBE_MESSAGES = 20
#: Camera stamps the probe reads (about 4 s at 30 Hz): enough spacings for a robust frame rate.
CAMERA_PROBE_MESSAGES = 120
NS = S.NS
#: Per-frame feature: the camera stamp the frame was synchronised to (int64 nanoseconds, recording clock;
#: float seconds would lose it: epoch seconds in float32 have a resolution of about 2 minutes).
SOURCE_TIME_FEATURE = "source_timestamp"


@dataclass
class RecordingProbe:
    """What a first look at a recording found (enough to validate it and size the dataset).

    joint_topic_names: topic -> joint names published there. joint_source: recorded joint name ->
    topic. period_ns: nominal period per joint topic and for the camera. clocks: topic -> choice.
    intrinsics: source-frame intrinsics. plan: how frames are stored.
    """

    path: Path
    backend: str
    joint_topic_names: dict[str, list[str]]
    joint_source: dict[str, str]
    period_ns: dict[str, int]
    clocks: dict[str, S.ClockChoice]
    intrinsics: Intrinsics
    plan: FrameTransform
    command_names: dict[str, list[str]] = field(default_factory=dict)
    camera_spacings_ns: tuple[int, ...] = ()  # positive spacings of the probed camera stamps

    @property
    def camera_fps(self) -> float:
        p = self.period_ns.get("camera", 0)
        return NS / p if p else 30.0


def _stamp(choice: S.ClockChoice, header_ns: int, log_ns: int) -> int:
    return log_ns if choice.source == "log" else header_ns


def probe_recording(path: str | Path, emb: Embodiment, bag: Bag | None = None,
                    skip_damaged: bool = False) -> RecordingProbe:
    """Check topics and joint names, find clocks, periods and intrinsics. Raises BadInput.
    ``skip_damaged``: read around damaged MCAP records (``--allow-damaged``)."""
    own = bag is None
    bag = bag or open_bag(path, skip_damaged)
    try:
        return _probe(Path(path), emb, bag)
    finally:
        if own:
            bag.close()


def _require_topic(bag: Bag, topic: str, what: str) -> None:
    if topic not in bag.topics:
        have = ", ".join(sorted(bag.topics)) or "no topics"
        raise BadInput(bag.path, f"{what} topic {topic!r} is not in the recording (it has: {have})")


def _probe(path: Path, emb: Embodiment, bag: Bag) -> RecordingProbe:
    cam = emb.camera
    if not bag.topics:
        raise BadInput(path, "recording has no (readable) topics: empty bag")
    _require_topic(bag, cam.image_topic, "camera image")
    if cam.info_topic:
        _require_topic(bag, cam.info_topic, "camera info")
    for t in emb.joint_state_topics:
        _require_topic(bag, t, "joint state")
    for t in emb.actions.command_topics if emb.actions.source == "command" else ():
        _require_topic(bag, t, "command")
    if cam.extrinsics_tf is not None and not any(t in bag.topics for t in emb.tf_topics + emb.tf_static_topics):
        raise BadInput(path, f"camera extrinsics come from TF but none of {list(emb.tf_topics + emb.tf_static_topics)} "
                             f"is in the recording")

    joint_topics = list(emb.joint_state_topics)
    cmd_topics = list(emb.actions.command_topics) if emb.actions.source == "command" else []
    wanted = joint_topics + cmd_topics + [cam.image_topic] + ([cam.info_topic] if cam.info_topic else [])
    firsts: dict[str, list[tuple[int, int]]] = {t: [] for t in joint_topics + cmd_topics + ["camera"]}
    names: dict[str, list[str]] = {}
    info: CameraInfo | None = None
    first_image: np.ndarray | None = None
    info_problem = ""
    for m in bag.messages(wanted):
        if m.topic == cam.info_topic:
            if info is None and isinstance(m.msg, CameraInfo):
                if m.msg.intrinsics is not None:
                    info = m.msg
                else:
                    info_problem = m.msg.problem
        elif m.topic == cam.image_topic:
            if isinstance(m.msg, ImageMessage) and len(firsts["camera"]) < CAMERA_PROBE_MESSAGES:
                firsts["camera"].append((m.msg.stamp_ns, m.log_ns))
                if first_image is None:
                    first_image = decode_image(m.msg)
        elif isinstance(m.msg, JointState):
            if len(firsts[m.topic]) < PROBE_MESSAGES:
                firsts[m.topic].append((m.msg.stamp_ns, m.log_ns))
                names.setdefault(m.topic, m.msg.names)
        joints_done = all(len(firsts[t]) >= PROBE_MESSAGES for t in joint_topics + cmd_topics)
        if joints_done and firsts["camera"] and (info is not None or not cam.info_topic):
            break
    seen = len(firsts["camera"])
    if 0 < seen < CAMERA_PROBE_MESSAGES:
        # the rest of the camera stamps from the camera topic alone: the joint states of those
        # seconds (the bulk of the messages) are not deserialised twice
        images = (m for m in bag.messages([cam.image_topic]) if isinstance(m.msg, ImageMessage))
        for k, m in enumerate(images):
            if k >= CAMERA_PROBE_MESSAGES:
                break
            if k >= seen:
                firsts["camera"].append((m.msg.stamp_ns, m.log_ns))
    if not firsts["camera"]:
        raise BadInput(path, f"camera topic {cam.image_topic!r} has no image messages")
    for t in joint_topics:
        if t not in names:
            raise BadInput(path, f"joint state topic {t!r} has no JointState messages")

    joint_source: dict[str, str] = {}
    for t in joint_topics:
        for n in names[t]:
            joint_source.setdefault(n, t)
    for n in emb.recorded_joint_names():
        if n not in joint_source:
            raise BadInput(path, f"joint {n!r} is not published on {joint_topics} "
                                 f"(they publish: {', '.join(sorted(joint_source)[:12])}"
                                 f"{' ...' if len(joint_source) > 12 else ''})")
    command_names = {t: names.get(t, []) for t in cmd_topics}

    sync = emb.sync
    clocks = {}
    period = {}
    for t, pairs in firsts.items():
        if not pairs:
            continue
        h, l = zip(*pairs)
        choice = S.choose_clock(h, l, sync.clock, sync.clock_tolerance_s)
        key = cam.image_topic if t == "camera" else t
        clocks[key] = choice
        period[t] = S.nominal_period_ns([_stamp(choice, a, b) for a, b in pairs])
    cam_stamps = sorted(_stamp(clocks[cam.image_topic], a, b) for a, b in firsts["camera"])
    spacings = tuple(int(d) for d in np.diff(np.asarray(cam_stamps, dtype=np.int64)) if d > 0)

    if cam.intrinsics_file is not None:
        intr = load_intrinsics(cam.intrinsics_file)
    elif info is not None:
        intr = info.intrinsics
    else:
        raise BadInput(path, f"no usable CameraInfo on {cam.info_topic!r}" + (f" ({info_problem})" if info_problem else ""))
    if first_image is not None and (first_image.shape[1], first_image.shape[0]) != (intr.width, intr.height):
        raise BadInput(path, f"images are {first_image.shape[1]}x{first_image.shape[0]} but the intrinsics "
                             f"are for {intr.width}x{intr.height}")
    plan = stored_frame_transform(intr.width, intr.height, cam.resize)
    if plan.size[0] % 2 or plan.size[1] % 2:
        raise BadInput(path, f"stored frames would be {plan.size[0]}x{plan.size[1]}; the video needs even "
                             f"sizes: set camera.resize")
    return RecordingProbe(path, bag.backend, {t: names[t] for t in joint_topics}, joint_source, period,
                          clocks, intr, plan, command_names, spacings)


def dataset_fps(probes: list[RecordingProbe]) -> int:
    """The dataset frame rate (frames/s, rounded) of recordings from one camera: one over the
    median camera-stamp spacing pooled over all recordings, so dropped frames or a jittery first
    recording do not shift it."""
    spacings = [d for p in probes for d in p.camera_spacings_ns]
    period = float(np.median(spacings)) if spacings else NS / 30.0
    return max(1, int(round(NS / period)))


@dataclass
class _Pending:
    stamp_ns: int
    log_ns: int
    msg: ImageMessage


@dataclass
class _Ready:
    """A synchronised frame waiting for its action (state, ee poses, hand joints at this frame)."""

    stamp_ns: int
    rgb: np.ndarray
    keypoints: np.ndarray  # (2, 21, 4)
    state: np.ndarray
    ee: dict[str, np.ndarray]
    hand_all: dict[str, np.ndarray]


@dataclass
class ConvertResult:
    """What a conversion produced: the sync report, meta for the episode, and frames written."""

    report: S.SyncReport
    meta: dict
    frames: int
    timings_s: dict = field(default_factory=dict)  # seconds per section (decode, fk_project, write, total)


class RecordingConverter:
    """Streams one recording through synchronisation, FK, projection and actions.

    ``emit(frame)`` receives dicts with ``observation.images.rgb`` (H, W, 3) uint8,
    ``observation.keypoints`` (168,) float32, ``observation.state`` (n,) float32,
    ``action`` (D,) float32, ``source_timestamp`` (1,) int64 nanoseconds (the camera stamp).
    """

    def __init__(self, emb: Embodiment, chunk_frames: int = 64, allow_damaged: bool = False):
        self.emb = emb
        self.allow_damaged = allow_damaged
        self.rig = RigModel(emb)
        self.chunk = max(1, int(chunk_frames))
        self.state_names = emb.recorded_joint_names()
        self.action_names = action_names(emb, self.rig.hand_joint_names)

    def run(self, path: str | Path, emit: Callable[[dict], None], probe: RecordingProbe | None = None) -> ConvertResult:
        """Convert the recording at ``path``; a damaged recording (unreadable chunks, records or
        messages) is a BadInput unless ``allow_damaged``, which converts what is readable and
        reports the damage in the sync report (``damaged``, ``messages_unreadable``, a warning).
        ``probe``: this recording's :func:`probe_recording` result when the caller has one."""
        path = Path(path)
        damage = scan_recording(path)
        if damage and not self.allow_damaged:
            raise damage_error(damage)
        with open_bag(path, skip_damaged=bool(damage)) as bag:
            probe = probe or probe_recording(path, self.emb, bag)
            run = _Run(self, probe, emit)
            run.report.damaged = [d.to_json() for d in damage]
            run.report.warnings += [f"damaged recording, converted what is readable: {d.describe()}" for d in damage]
            result = run.stream(bag)
        unreadable = result.report.messages_unreadable
        if unreadable and not self.allow_damaged:
            raise BadInput(path, f"damaged recording: {unreadable} messages do not deserialise "
                                 f"({result.report.first_unreadable}); --allow-damaged converts the rest")
        if unreadable:
            result.report.warnings.append(f"{unreadable} messages do not deserialise and were skipped")
            result.meta["sync"] = result.report.to_json()
        return result


class _Run:
    """State of one conversion (buffers, pending frames, report)."""

    def __init__(self, conv: RecordingConverter, probe: RecordingProbe, emit: Callable[[dict], None]):
        self.c, self.p, self.emit = conv, probe, emit
        emb = conv.emb
        self.emb = emb
        self.report = S.SyncReport()
        for topic, ch in probe.clocks.items():
            self.report.clocks[topic] = ch.source
            if ch.source == "log" and ch.reason:
                self.report.warnings.append(f"{topic}: {ch.reason}; using log time instead")
        self.max_gap = {t: int(emb.sync.max_gap_periods * (probe.period_ns.get(t) or NS // 100))
                        for t in emb.joint_state_topics}
        keep = max(2 * NS, 4 * max(self.max_gap.values()))
        # per joint topic: the state columns it provides; its buffer holds only those joints
        self.state_cols = {t: [k for k, n in enumerate(conv.state_names) if probe.joint_source[n] == t]
                           for t in emb.joint_state_topics}
        self.col = {t: {conv.state_names[k]: i for i, k in enumerate(cols)} for t, cols in self.state_cols.items()}
        self.buffers = {t: S.SampleBuffer(len(self.state_cols[t]), keep) for t in emb.joint_state_topics}
        self.cmd_buffers = {t: S.SampleBuffer(len(conv.state_names), keep) for t in probe.command_names}
        self.tf = S.TfBuffer(keep_ns=max(10 * NS, 2 * keep))  # > the chunk latency
        self.pending: deque[_Pending] = deque()
        self.ready: list[_Pending] = []
        self.lookahead: deque[_Ready] = deque()
        self.out_intr = probe.plan.intrinsics(probe.intrinsics)
        self.fixed_T_cam_base = (invert_transform(emb.camera.extrinsics)
                                 if emb.camera.extrinsics is not None else None)
        self.first_T_base_camera: np.ndarray | None = None
        self.frames = 0
        self.latest_log = 0
        self.timings: Counter = Counter()
        self._name_maps: dict[str, tuple[list[str], np.ndarray, np.ndarray]] = {}
        self._t_start = time.perf_counter()
        quality = []
        for side in SIDES:
            quality.append(emb.hands[side].quality() if side in emb.hands else ["missing"] * NUM_KEYPOINTS)
        self.quality = quality
        self.mapped = np.array([[q != "missing" for q in row] for row in quality])  # (2, 21)

    # ---- streaming -------------------------------------------------------------------------
    def stream(self, bag: Bag) -> ConvertResult:
        emb, cam = self.emb, self.emb.camera
        cmd_topics = set(self.cmd_buffers)
        topics = list(emb.joint_state_topics) + [cam.image_topic] + list(cmd_topics)
        if cam.extrinsics_tf is not None:
            topics += [t for t in emb.tf_topics + emb.tf_static_topics if t in bag.topics]
        static_topics = set(emb.tf_static_topics)
        cam_clock = self.p.clocks[cam.image_topic]
        for m in bag.messages(topics):
            self.latest_log = max(self.latest_log, m.log_ns)
            if m.msg is None and m.problem:
                self.report.messages_unreadable += 1
                self.report.first_unreadable = self.report.first_unreadable or (
                    f"first: {m.topic} at log time {m.log_ns} ns {m.problem}")
            if m.topic == cam.image_topic:
                if not isinstance(m.msg, ImageMessage):
                    self.report.frames_seen += 1
                    self.report.drop(S.UNDECODABLE)
                    continue
                self.report.frames_seen += 1
                stamp = _stamp(cam_clock, m.msg.stamp_ns, m.log_ns)
                self.report.note_camera_stamp(stamp, self.p.period_ns.get("camera", 0))
                self.pending.append(_Pending(stamp, m.log_ns, m.msg))
            elif m.topic in self.buffers and isinstance(m.msg, JointState):
                self._add_joint(self.buffers[m.topic], self.col[m.topic], m.topic, m.msg, m.log_ns)
            elif m.topic in cmd_topics and isinstance(m.msg, JointState):
                self._add_command(m.topic, m.msg, m.log_ns)
            elif isinstance(m.msg, TfMessage):
                for parent, child, stamp, T in m.msg.transforms:
                    if stamp and cam_clock.source == "log":  # headers untrusted: TF on log time too
                        stamp = m.log_ns
                    self.tf.add(parent, child, stamp, T, static=m.topic in static_topics)
            self._resolve(final=False)
        self._resolve(final=True)
        self._process(self.ready, final=True)
        self.ready = []
        self._check_tf_frames()
        self._finish_lookahead()
        self.report.frames_kept = self.frames
        self.timings["total"] = time.perf_counter() - self._t_start
        return ConvertResult(self.report, self._meta(), self.frames, dict(self.timings))

    def _check_tf_frames(self) -> None:
        """Frames dropped for want of a camera transform whose frames the TF tree never had: say
        which frames it has."""
        if not self.report.dropped.get(S.NO_TF) or self.emb.camera.extrinsics_tf is None:
            return
        have = self.tf.frames()
        absent = [f for f in self.emb.camera.extrinsics_tf if f.lstrip("/") not in have]
        if absent:
            raise BadInput(self.p.path, f"camera.extrinsics.tf: frame {absent[0]!r} is not in the recording's TF tree "
                                        f"(it has: {', '.join(have) or 'no frames'})")

    def _add_joint(self, buf: S.SampleBuffer, col: dict[str, int], topic: str, msg: JointState, log_ns: int) -> None:
        cached = self._name_maps.get(topic)
        if cached is None or cached[0] != msg.names:  # name order usually repeats: map once
            pairs = [(j, col[n]) for j, n in enumerate(msg.names) if n in col]
            cached = (list(msg.names), np.array([a for a, _ in pairs], dtype=np.int64),
                      np.array([b for _, b in pairs], dtype=np.int64))
            self._name_maps[topic] = cached
        _, src, dst = cached
        v = np.full(buf.width, np.nan)
        v[dst] = msg.position[src]
        buf.add(_stamp(self.p.clocks[topic], msg.stamp_ns, log_ns), v)

    def _add_command(self, topic: str, msg: JointState, log_ns: int) -> None:
        clock = self.p.clocks.get(topic, S.ClockChoice("header"))
        idx = {n: i for i, n in enumerate(self.c.state_names)}
        v = np.full(len(self.c.state_names), np.nan)
        for n, x in zip(msg.names, msg.position):
            if n in idx:
                v[idx[n]] = x
        self.cmd_buffers[topic].add(_stamp(clock, msg.stamp_ns, log_ns), v)

    def _resolve(self, final: bool) -> None:
        """Move pending frames whose joint brackets are complete (or can never be) to ``ready``."""
        while self.pending:
            f = self.pending[0]
            done = final
            if not done:
                done = True
                for t, buf in self.buffers.items():
                    latest = buf.latest_ns
                    if latest is None or latest < f.stamp_ns:
                        # still waiting, unless the recording has moved on long past this frame
                        if self.latest_log - f.log_ns < self.max_gap[t] + NS:
                            done = False
                            break
            if not done:
                break
            self.ready.append(self.pending.popleft())
            if len(self.ready) >= self.c.chunk:
                self._process(self.ready, final=False)
                self.ready = []

    # ---- chunk processing ------------------------------------------------------------------
    def _process(self, frames: list[_Pending], final: bool) -> None:
        if not frames:
            return
        frames = sorted(frames, key=lambda f: f.stamp_ns)
        stamps = np.array([f.stamp_ns for f in frames], dtype=np.int64)
        n = len(frames)
        state = np.full((n, len(self.c.state_names)), np.nan)
        ok = np.ones(n, dtype=bool)
        reason = [""] * n
        # decode first: an undecodable frame is counted as such whatever else is wrong with it
        rgbs: list[np.ndarray | None] = [None] * n
        t0 = time.perf_counter()
        reduction = self.p.plan.jpeg_reduction
        for i in range(n):
            rgb = decode_image(frames[i].msg, reduction)
            if rgb is None or not self.p.plan.accepts(rgb):
                ok[i], reason[i] = False, S.UNDECODABLE
            else:
                rgbs[i] = rgb
        self.timings["decode"] += time.perf_counter() - t0
        for t, buf in self.buffers.items():
            vals, good, why = buf.interpolate(stamps, self.max_gap[t])
            for i in range(n):
                if not good[i] and ok[i]:
                    ok[i], reason[i] = False, why[i]
            state[:, self.state_cols[t]] = vals
            if t == self.emb.joint_state_topics[0]:
                for i in range(n):
                    self.report.note_dt(buf.nearest_abs_dt_ns(int(stamps[i])))
            self._note_gaps(buf, stamps)
        for i in range(n):
            if ok[i] and not np.isfinite(state[i]).all():
                ok[i], reason[i] = False, S.NON_FINITE
        # camera pose per frame
        T_cam_base = np.zeros((n, 4, 4))
        for i in range(n):
            if not ok[i]:
                continue
            if self.fixed_T_cam_base is not None:
                T_cam_base[i] = self.fixed_T_cam_base
                continue
            parent, child = self.emb.camera.extrinsics_tf
            T = self.tf.lookup(parent, child, int(stamps[i]))
            if T is None:
                ok[i], reason[i] = False, S.NO_TF
                continue
            if self.first_T_base_camera is None:
                self.first_T_base_camera = T
            T_cam_base[i] = invert_transform(T)
        for r in reason:
            if r:
                self.report.drop(r)
        keep = np.flatnonzero(ok)
        t0 = time.perf_counter()
        for i in keep:
            rgbs[i] = self.p.plan.image(rgbs[i])
        self.timings["resize"] += time.perf_counter() - t0
        if len(keep):
            t0 = time.perf_counter()
            pose = self.c.rig.forward(state[keep])  # batched FK over the chunk
            pts = pose.keypoints_base  # (K, 2, 21, 3)
            K = len(keep)
            cam_pts = np.einsum("kij,kpj->kpi", T_cam_base[keep, :3, :3], pts.reshape(K, -1, 3)) \
                + T_cam_base[keep, None, :3, 3]
            px = project_points(cam_pts.reshape(-1, 3), self.out_intr).reshape(K, NUM_HANDS, NUM_KEYPOINTS, 3)
            uvd = px.copy()
            uvd[..., 0] /= self.out_intr.width
            uvd[..., 1] /= self.out_intr.height
            kp = from_uvd(uvd, np.broadcast_to(self.mapped, uvd.shape[:-1]))
            self.timings["fk_project"] += time.perf_counter() - t0
            for j, i in enumerate(keep):
                self._push(_Ready(int(stamps[i]), rgbs[i], kp[j], state[i],
                                  {s: T[j] for s, T in pose.ee.items()},
                                  {s: q[j] for s, q in pose.hand_joints_all.items()}))
        # forget joint samples no pending frame can need any more
        oldest = self.pending[0].stamp_ns if self.pending else (int(stamps[-1]) if not final else None)
        if oldest is not None:
            for buf in list(self.buffers.values()) + list(self.cmd_buffers.values()):
                buf.trim_before(oldest)

    def _note_gaps(self, buf: S.SampleBuffer, stamps: np.ndarray) -> None:
        t = buf.times_ns()
        if len(t) < 2:
            return
        j = np.searchsorted(t, stamps)
        inside = (j > 0) & (j < len(t))
        if inside.any():
            gaps = t[j[inside]] - t[j[inside] - 1]
            self.report.note_gap(int(gaps.max()))

    def _push(self, frame: _Ready) -> None:
        """Emit frames once their action is defined."""
        a = self.emb.actions
        if a.source == "command":
            action = self._command_action(frame)
            if action is None:
                self.report.drop(S.STALE_COMMAND)
                return
            self._emit(frame, action)
            return
        self.lookahead.append(frame)
        if len(self.lookahead) > a.horizon:
            target = self.lookahead[a.horizon]  # the state `horizon` kept frames later
            current = self.lookahead.popleft()
            action = build_actions(self.emb, target.state[None], {s: T[None] for s, T in target.ee.items()},
                                   {s: q[None] for s, q in target.hand_all.items()})[0]
            self._emit(current, action)

    def _finish_lookahead(self) -> None:
        """The last ``horizon`` frames have no later state: drop them or hold the last state."""
        a = self.emb.actions
        if a.source != "observed":
            return
        self.report.last_frames = a.last_frames
        if not self.lookahead:
            return
        if a.last_frames == "hold":
            last = self.lookahead[-1]
            action = build_actions(self.emb, last.state[None], {s: T[None] for s, T in last.ee.items()},
                                   {s: q[None] for s, q in last.hand_all.items()})[0]
            while self.lookahead:
                self._emit(self.lookahead.popleft(), action)
                self.report.actions_held += 1
        else:
            self.report.drop(S.NO_ACTION, len(self.lookahead))
            self.lookahead.clear()

    def _command_action(self, frame: _Ready) -> np.ndarray | None:
        max_age = int(self.emb.actions.max_age_s * NS)
        q = np.full(len(self.c.state_names), np.nan)
        for buf in self.cmd_buffers.values():
            v = buf.as_of(frame.stamp_ns, max_age)  # never a command from after the frame
            if v is not None:
                q = np.where(np.isfinite(v), v, q)
        if not np.isfinite(q).all():
            return None
        pose = self.c.rig.forward(q[None])
        return build_actions(self.emb, q[None], pose.ee, pose.hand_joints_all)[0]

    def _emit(self, frame: _Ready, action: np.ndarray) -> None:
        t0 = time.perf_counter()
        self.emit({"observation.images.rgb": frame.rgb,
                   "observation.keypoints": to_flat(frame.keypoints[None])[0],
                   "observation.state": frame.state.astype(np.float32),
                   "action": action.astype(np.float32),
                   SOURCE_TIME_FEATURE: np.array([frame.stamp_ns], dtype=np.int64)})
        self.timings["write"] += time.perf_counter() - t0
        self.frames += 1

    # ---- metadata --------------------------------------------------------------------------
    def _meta(self) -> dict:
        emb, cam = self.emb, self.emb.camera
        T_base_camera = cam.extrinsics if cam.extrinsics is not None else self.first_T_base_camera
        return {
            "source": str(self.p.path),
            "reader": self.p.backend,
            "embodiment": emb.name,
            "robot_type": emb.robot_type,
            "base_frame": emb.base_frame,
            "intrinsics": self.out_intr.to_json(),
            "source_intrinsics": self.p.intrinsics.to_json(),
            "original_image_size": list(self.p.plan.source_size),
            "frame_transform": self.p.plan.episode_record(),
            "extrinsics": {"T_base_camera": None if T_base_camera is None else np.asarray(T_base_camera).tolist(),
                           "source": "tf" if cam.extrinsics_tf else "config",
                           "tf_frames": list(cam.extrinsics_tf) if cam.extrinsics_tf else None},
            "keypoint_quality": self.quality,
            "state_names": emb.state_names(),  # as in info.json: <side>.<URDF joint>
            "state_recorded_names": list(self.c.state_names),  # the same joints as the recording names them
            "action": {"layout": emb.actions.layout, "source": emb.actions.source,
                       "horizon": emb.actions.horizon, "ee_frame": emb.actions.ee_frame,
                       "last_frames": emb.actions.last_frames if emb.actions.source == "observed" else None,
                       "rotation": "6d: first two columns of R (r11 r21 r31 r12 r22 r32)",
                       "names": list(self.c.action_names)},
            "sync": self.report.to_json(),
        }
