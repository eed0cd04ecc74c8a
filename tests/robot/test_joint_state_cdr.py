"""The fast JointState reader gives exactly what rosbags' generic deserialiser gives, message by
message, on a real rosbag2 MCAP written with rosbags (changing frame ids, empty and full velocity
and effort, NaN positions, names that change mid-recording, a malformed and a truncated message),
and hands every message it cannot read exactly back to the generic path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from robot_helpers import SHARED_DATA

from skelpipe.robot.bags import JOINT_STATE, normalise, open_bag
from skelpipe.robot.cdr import JointStateCdr

ARM = [f"fr3_joint{i}" for i in range(1, 8)]
HAND = [f"right_hand_joint{i}" for i in range(12)]


def _store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _joint_state(store, k: int, names: list[str], frame: str, moving: bool, n_pos: int | None = None):
    T = store.types
    stamp = T["builtin_interfaces/msg/Time"](sec=1_700_000_000 + k // 100, nanosec=(k % 100) * 10_000_000 + 7)
    q = np.linspace(-1, 1, len(names) if n_pos is None else n_pos) * (k + 1) / 7
    if k % 13 == 5:
        q[1] = np.nan
    vel = np.full(len(q), 0.5) if moving else np.zeros(0)
    return T["sensor_msgs/msg/JointState"](header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame),
                                          name=list(names), position=q, velocity=vel, effort=vel * 2)


def _messages(store) -> list[tuple[str, int, bytes]]:
    """(topic, log ns, CDR bytes): two topics, the hand's names changing at message 40."""
    out = []
    for k in range(80):
        frame = "base" * (k % 3)                                       # frame_id of 0, 4 and 8 bytes
        out.append(("/arm/joint_states", 10 * k, store.serialize_cdr(
            _joint_state(store, k, ARM, frame, moving=k % 2 == 0), JOINT_STATE)))
        hand = HAND if k < 40 else HAND[:6] + ["thumb_extra"] + HAND[6:]
        raw = store.serialize_cdr(_joint_state(store, k, hand, "", moving=k % 5 == 0,
                                               n_pos=3 if k == 50 else None), JOINT_STATE)
        if k == 60:
            raw = raw[: len(raw) - 30]                                 # cut inside the position values
        out.append(("/hand/joint_states", 10 * k + 5, bytes(raw)))
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, list]:
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _store()
    path = tmp_path_factory.mktemp("cdr") / "bag"
    messages = _messages(store)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {t: writer.add_connection(t, JOINT_STATE, typestore=store) for t in sorted({t for t, _, _ in messages})}
        for topic, log_ns, raw in messages:
            writer.write(conns[topic], log_ns, raw)
    return path, messages


def _generic(store, topic: str, raw: bytes):
    """What rosbags' deserialiser and our normalisation give (None: it does not deserialise)."""
    try:
        return normalise(JOINT_STATE, store.deserialize_cdr(raw, JOINT_STATE))
    except Exception:
        return None


def _same(a, b) -> bool:
    return (a.stamp_ns == b.stamp_ns and a.names == b.names
            and np.array_equal(a.position, b.position, equal_nan=True) and a.position.dtype == np.float64)


def test_the_bag_reads_every_message_as_the_generic_path_does(recording):
    path, messages = recording
    store = _store()
    with open_bag(path) as bag:
        assert bag.cdr_joint_states
        got = list(bag.messages())
    assert [(m.topic, m.log_ns) for m in got] == [(t, n) for t, n, _ in messages]
    for m, (topic, _, raw) in zip(got, messages):
        want = _generic(store, topic, raw)
        if want is None:
            assert m.msg is None and m.problem.startswith("does not deserialise")
        else:
            assert m.msg is not None and _same(m.msg, want), (topic, m.log_ns)
    hand = [m.msg for m in got if m.topic == "/hand/joint_states"]
    assert hand[50].position.shape == (13,) and np.isnan(hand[50].position).all()   # 3 values for 13 names
    assert hand[60] is None                                                         # the truncated one


def test_the_fast_path_reads_a_topic_after_its_first_message_and_hands_back_what_it_cannot(recording):
    _, messages = recording
    store = _store()
    arm = [raw for t, _, raw in messages if t == "/arm/joint_states"]
    hand = [raw for t, _, raw in messages if t == "/hand/joint_states"]
    reader = JointStateCdr()
    assert reader.read(arm[0]) is None                                  # nothing learned yet
    first = _generic(store, "/arm/joint_states", arm[0])
    reader.learn(arm[0], first.stamp_ns, first.names, first.position)
    assert reader.trusted
    for raw in arm:                                                     # every arm message, fast
        stamp, names, position = reader.read(raw)
        assert _same(type(first)(stamp, names, position), _generic(store, "/arm/joint_states", raw))
    hand_reader = JointStateCdr()
    ref = _generic(store, "/hand/joint_states", hand[0])
    hand_reader.learn(hand[0], ref.stamp_ns, ref.names, ref.position)
    assert hand_reader.read(hand[39]) is not None
    assert hand_reader.read(hand[40]) is None                           # the names changed
    new = _generic(store, "/hand/joint_states", hand[40])
    hand_reader.learn(hand[40], new.stamp_ns, new.names, new.position)  # ... and are learned
    assert hand_reader.trusted and hand_reader.read(hand[41])[1] == new.names
    bad = _generic(store, "/hand/joint_states", hand[50])                # 3 positions for 13 names
    hand_reader.learn(hand[50], bad.stamp_ns, bad.names, bad.position)
    assert hand_reader.trusted and hand_reader.read(hand[50]) is None   # teaches nothing, stays generic
    assert hand_reader.read(hand[20][:-9]) is None                      # short buffer
    big_endian = b"\x00\x00" + hand[20][2:]
    assert hand_reader.read(big_endian) is None


def test_a_topic_whose_first_message_reads_differently_is_never_read_fast(recording):
    _, messages = recording
    raw = next(raw for t, _, raw in messages if t == "/arm/joint_states")
    ref = _generic(_store(), "/arm/joint_states", raw)
    reader = JointStateCdr()
    reader.learn(raw, ref.stamp_ns + 1, ref.names, ref.position)        # a definition we would misread
    assert not reader.trusted and reader.read(raw) is None


@pytest.mark.parametrize("folder", ["ros2_all_types_mcap", "ros2_all_types_sqlite3"])
def test_real_rosbag2_joint_states_read_as_the_generic_path(folder):
    path = SHARED_DATA / "bags" / folder
    if not path.is_dir():
        pytest.skip("../shared/data is not present")
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.msgtype == JOINT_STATE]
        want = [normalise(JOINT_STATE, reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages(conns)]
    with open_bag(path) as bag:
        got = [m.msg for m in bag.messages([c.topic for c in conns])]
    assert len(got) == len(want) == 2 and all(_same(a, b) for a, b in zip(got, want))
