"""Robot recordings behind one interface: ``open_bag(path)`` -> :class:`Bag`.

Back-ends (chosen from the file):
- rosbag2 folders (mcap or sqlite3 storage), ROS 2 MCAP files (profile ``ros2``, CDR) and ROS 1
  ``.bag`` files: rosbags' ``AnyReader``;
- ROS 1 bags whose embedded definitions AnyReader rejects (old ``roslib/Header``):
  ``rosbags.rosbag1.Reader`` + the Noetic typestore (with ``tf2_msgs/TFMessage`` registered);
- MCAP with JSON message encoding: the ``mcap`` reader + ``json``.

Messages come out in log-time order, one at a time, normalised to small dataclasses
(:class:`JointState`, :class:`ImageMessage`, :class:`CameraInfo`, :class:`TfMessage`). Nothing
reads a whole topic; images stay encoded until decoded by the caller.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..camera import Intrinsics, intrinsics_from_camera_info, make_transform, quat_to_matrix
from ..errors import BadInput
from .cdr import JointStateCdr
from .integrity import damage_error, readable_mcap_messages, recording_files, scan_recording

JOINT_STATE = "sensor_msgs/msg/JointState"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"


@dataclass
class JointState:
    """stamp_ns: header stamp (ns). names: joint names. position: (n,) float64 radians / metres."""

    stamp_ns: int
    names: list[str]
    position: np.ndarray


@dataclass
class ImageMessage:
    """A camera frame, still encoded. compressed: ``data`` is JPEG/PNG bytes (``encoding`` = the
    format string); raw: ``data`` is the pixel buffer of an ``Image`` (``encoding`` rgb8, ...)."""

    stamp_ns: int
    compressed: bool
    encoding: str
    data: bytes
    width: int = 0
    height: int = 0
    step: int = 0


@dataclass
class CameraInfo:
    """stamp_ns and the intrinsics (None with ``problem`` set when the message is unusable)."""

    stamp_ns: int
    intrinsics: Intrinsics | None
    problem: str = ""


@dataclass
class TfMessage:
    """transforms: (parent, child, stamp_ns, (4, 4) T_parent_child)."""

    transforms: list[tuple[str, str, int, np.ndarray]]


@dataclass
class BagMessage:
    """One message in log-time order. msg: a normalised dataclass, or None if it did not deserialise
    (``problem`` says why)."""

    topic: str
    log_ns: int
    msgtype: str
    msg: Any
    problem: str = ""


# ---- normalisation (works on rosbags objects and on JSON dicts) -----------------------------

_ABSENT = object()


def _get(obj: Any, *names: str, default: Any = None) -> Any:
    """First present field of a message object or JSON dict (hot path: no ABC isinstance checks)."""
    if isinstance(obj, dict):
        for n in names:
            if n in obj:
                return obj[n]
        return default
    for n in names:
        value = getattr(obj, n, _ABSENT)
        if value is not _ABSENT:
            return value
    return default


def _stamp_ns(obj: Any) -> int:
    header = _get(obj, "header")
    stamp = _get(header, "stamp") if header is not None else None
    if stamp is None:
        return 0
    sec = _get(stamp, "sec", "secs", default=0)
    nsec = _get(stamp, "nanosec", "nsecs", default=0)
    return int(sec) * 1_000_000_000 + int(nsec)


def _bytes(data: Any) -> bytes:
    if isinstance(data, (bytes, bytearray)):
        return bytes(data)
    if isinstance(data, str):  # JSON encoders write bytes as base64 or lists
        import base64

        return base64.b64decode(data)
    return np.asarray(data, dtype=np.uint8).tobytes()


def _transform(tf: Any) -> np.ndarray:
    t = _get(tf, "translation")
    r = _get(tf, "rotation")
    xyz = [float(_get(t, k)) for k in ("x", "y", "z")]
    q = [float(_get(r, k)) for k in ("x", "y", "z", "w")]
    return make_transform(quat_to_matrix(q), xyz)


def normalise(msgtype: str, obj: Any) -> Any:
    """Turn a deserialised ROS message (object or JSON dict) into our dataclasses; other types pass."""
    msgtype = canonical_type(msgtype)
    if msgtype == JOINT_STATE:
        names = list(_get(obj, "name", default=[]))
        pos = np.asarray(_get(obj, "position", default=[]), dtype=np.float64).reshape(-1)
        if len(pos) != len(names):
            pos = np.full(len(names), np.nan)  # malformed message: no usable values
        return JointState(_stamp_ns(obj), names, pos)
    if msgtype == IMAGE:
        return ImageMessage(_stamp_ns(obj), False, str(_get(obj, "encoding", default="")),
                            _bytes(_get(obj, "data", default=b"")), int(_get(obj, "width", default=0)),
                            int(_get(obj, "height", default=0)), int(_get(obj, "step", default=0)))
    if msgtype == COMPRESSED_IMAGE:
        return ImageMessage(_stamp_ns(obj), True, str(_get(obj, "format", default="")),
                            _bytes(_get(obj, "data", default=b"")))
    if msgtype == CAMERA_INFO:
        try:
            return CameraInfo(_stamp_ns(obj), intrinsics_from_camera_info(obj))
        except (ValueError, KeyError, TypeError) as exc:
            return CameraInfo(_stamp_ns(obj), None, str(exc))
    if msgtype == TF_MESSAGE:
        out = []
        for ts in _get(obj, "transforms", default=[]):
            parent = str(_get(_get(ts, "header"), "frame_id", default=""))
            out.append((parent, str(_get(ts, "child_frame_id")), _stamp_ns(ts), _transform(_get(ts, "transform"))))
        return TfMessage(out)
    return obj


def canonical_type(name: str) -> str:
    """``sensor_msgs/JointState`` and ``sensor_msgs/msg/JointState`` -> the latter."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


# ---- back-ends ------------------------------------------------------------------------------

class Bag:
    """A recording: ``topics`` (topic -> canonical type), ``messages(topics)`` in log-time order."""

    path: Path
    topics: dict[str, str]
    backend: str

    def messages(self, topics: Sequence[str] | None = None) -> Iterator[BagMessage]:
        raise NotImplementedError

    def close(self) -> None:  # optional: a reader without open resources keeps this no-op
        pass

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _read_error(path: Path, exc: BaseException) -> BadInput:
    """The reader failed: name the damaged bytes when the file structure shows them."""
    try:
        damage = scan_recording(path)
    except Exception:  # the scan is best effort here; the reader's error stands
        damage = []
    if damage:
        return damage_error(damage, reader_failed=True)
    text = " ".join(str(exc).split())[:160] or exc.__class__.__name__
    return BadInput(path, f"unreadable or truncated recording ({text})")


class _RosbagsReaderBag(Bag):
    """The message loop shared by the rosbags-based readers; subclasses open ``_reader`` and say
    how raw bytes deserialise."""

    _reader: Any

    def _deserialize(self, raw: bytes, msgtype: str) -> Any:
        raise NotImplementedError

    def _raw_messages(self, conns: list) -> Iterator[tuple[Any, int, bytes]]:
        return self._reader.messages(connections=conns)

    #: whether JointState messages are ROS 2 CDR, which :class:`JointStateCdr` reads fast
    cdr_joint_states = False

    def messages(self, topics: Sequence[str] | None = None) -> Iterator[BagMessage]:
        conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
        if not conns:
            return
        fast = {c.topic: JointStateCdr() for c in conns
                if self.cdr_joint_states and canonical_type(c.msgtype) == JOINT_STATE}
        try:
            for conn, log_ns, raw in self._raw_messages(conns):
                msgtype = canonical_type(conn.msgtype)
                reader = fast.get(conn.topic) if msgtype == JOINT_STATE else None
                if reader is not None and (read := reader.read(raw)) is not None:
                    yield BagMessage(conn.topic, int(log_ns), msgtype, JointState(*read))
                    continue
                try:
                    obj = self._deserialize(raw, conn.msgtype)
                except Exception as exc:  # one bad message is counted, not fatal
                    yield BagMessage(conn.topic, int(log_ns), msgtype, None,
                                     f"does not deserialise ({exc.__class__.__name__})")
                    continue
                msg = normalise(msgtype, obj)
                if reader is not None:
                    reader.learn(raw, msg.stamp_ns, msg.names, msg.position)
                yield BagMessage(conn.topic, int(log_ns), msgtype, msg)
        except BadInput:
            raise
        except Exception as exc:  # truncated chunk, bad index, ...
            raise _read_error(self.path, exc) from None

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None


#: repr of a typestore's type definitions -> the first typestore with them, whose generated
#: deserialisers stay warm; per process (see :func:`_shared_typestore`)
_TYPESTORES: dict[str, Any] = {}


def _reuse_rosbags_types() -> None:
    """rosbags parses every connection's embedded message definition and generates its
    deserialisers again on each open (about 0.15 s a recording, most of a short recording's fixed
    cost). The parsers are pure functions of the definition text: memoise them once per process."""
    from rosbags.highlevel import anyreader

    if not hasattr(anyreader.get_types_from_msg, "cache_info"):
        anyreader.get_types_from_msg = lru_cache(maxsize=512)(anyreader.get_types_from_msg)
        anyreader.get_types_from_idl = lru_cache(maxsize=512)(anyreader.get_types_from_idl)


def _shared_typestore(store: Any) -> Any:
    """The process's typestore with the same type definitions as ``store`` (its generated
    deserialisers are kept between recordings), or ``store`` itself the first time."""
    key = repr(sorted(store.fielddefs.items()))
    return _TYPESTORES.setdefault(key, store)


class RosbagsBag(_RosbagsReaderBag):
    """rosbag2 folders, ROS 2 MCAP files and ROS 1 bags through ``rosbags.highlevel.AnyReader``."""

    backend = "rosbags"

    def __init__(self, path: Path, skip_damaged: bool = False):
        from rosbags.highlevel import AnyReader

        _reuse_rosbags_types()
        self.path = path
        self.skip_damaged = skip_damaged
        self._reader = AnyReader([path])
        try:
            self._reader.open()
        except Exception:
            self._reader = None
            raise
        self._reader.typestore = _shared_typestore(self._reader.typestore)
        self.topics = {c.topic: canonical_type(c.msgtype) for c in self._reader.connections}
        self.cdr_joint_states = bool(self._reader.is2)

    def _deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._reader.deserialize(raw, msgtype)

    def _raw_messages(self, conns: list) -> Iterator[tuple[Any, int, bytes]]:
        files = [f for f in recording_files(self.path) if f.suffix == ".mcap"]
        if not (self.skip_damaged and files):
            return super()._raw_messages(conns)
        by_topic = {c.topic: c for c in conns}  # MCAP: read around damaged records ourselves
        return ((by_topic[t], log_ns, raw) for t, log_ns, raw in readable_mcap_messages(files, set(by_topic)))


def ros1_typestore():
    """The Noetic typestore plus ``tf2_msgs/msg/TFMessage`` (which it lacks)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    if TF_MESSAGE not in store.fielddefs:
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE))
    return store


class Ros1FallbackBag(_RosbagsReaderBag):
    """ROS 1 bags with old embedded definitions: ``rosbag1.Reader`` + the Noetic typestore."""

    backend = "rosbag1+noetic"

    def __init__(self, path: Path):
        from rosbags.rosbag1 import Reader

        self.path = path
        self._reader = Reader(path)
        self._reader.open()
        self._store = ros1_typestore()
        self.topics = {c.topic: canonical_type(c.msgtype) for c in self._reader.connections}

    def _deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._store.deserialize_ros1(raw, canonical_type(msgtype))


class McapJsonBag(Bag):
    """MCAP files whose channels are JSON-encoded (any profile), read with the ``mcap`` library."""

    backend = "mcap+json"

    def __init__(self, path: Path):
        from mcap.reader import make_reader

        self.path = path
        self._file = open(path, "rb")
        try:
            self._reader = make_reader(self._file)
            summary = self._reader.get_summary()
            if summary is None:
                raise BadInput(path, "MCAP has no summary section (truncated or still being written)")
            self._types = {}
            self.topics = {}
            for ch in summary.channels.values():
                schema = summary.schemas.get(ch.schema_id)
                self._types[ch.id] = canonical_type(schema.name if schema else "")
                if ch.message_encoding == "json":
                    self.topics[ch.topic] = self._types[ch.id]
        except BadInput:
            self._file.close()
            raise
        except Exception as exc:  # any reader failure is one user-facing line
            self._file.close()
            raise _read_error(path, exc) from None

    def messages(self, topics: Sequence[str] | None = None) -> Iterator[BagMessage]:
        wanted = [t for t in (topics if topics is not None else list(self.topics)) if t in self.topics]
        if not wanted:
            return
        try:
            for _schema, channel, message in self._reader.iter_messages(topics=wanted, log_time_order=True):
                msgtype = self._types.get(channel.id, "")
                try:
                    obj = json.loads(message.data)
                except (ValueError, UnicodeDecodeError) as exc:
                    yield BagMessage(channel.topic, int(message.log_time), msgtype, None,
                                     f"is not valid JSON ({exc.__class__.__name__})")
                    continue
                yield BagMessage(channel.topic, int(message.log_time), msgtype, normalise(msgtype, obj))
        except Exception as exc:  # any reader failure is one user-facing line
            raise _read_error(self.path, exc) from None

    def close(self) -> None:
        self._file.close()


def _mcap_profile(path: Path) -> tuple[str, set[str]]:
    """(header profile, message encodings of the channels) of an MCAP file."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        profile = reader.get_header().profile
        summary = reader.get_summary()
        encodings = {c.message_encoding for c in summary.channels.values()} if summary else set()
    return profile, encodings


def open_bag(path: str | Path, skip_damaged: bool = False) -> Bag:
    """Open a recording (rosbag2 folder, ``.mcap``, ``.db3`` folder, ``.bag``). Raises BadInput.
    ``skip_damaged``: read MCAP storage around damaged records (see :mod:`.integrity`)."""
    path = Path(path)
    if not path.exists():
        raise BadInput(path, "recording not found")
    if path.is_file() and path.stat().st_size == 0:
        raise BadInput(path, "recording is empty (0 bytes)")
    magic = b""
    if path.is_file():
        with open(path, "rb") as fh:
            magic = fh.read(16)
    is_mcap = magic.startswith(b"\x89MCAP") or (path.suffix == ".mcap" and not magic.startswith(b"#ROSBAG"))
    is_ros1 = magic.startswith(b"#ROSBAG") or (path.suffix == ".bag" and not is_mcap)
    try:
        if path.is_file() and is_mcap:
            profile, encodings = _mcap_profile(path)
            if profile != "ros2" and "cdr" not in encodings:
                if "json" not in encodings:
                    raise BadInput(path, f"MCAP profile {profile!r} with encodings {sorted(encodings)} "
                                         f"is not supported (ros2/CDR or JSON)")
                return McapJsonBag(path)
        if path.is_file() and is_ros1:
            try:
                return RosbagsBag(path)
            except BadInput:
                raise
            except Exception:  # old embedded definitions: use the fallback
                return Ros1FallbackBag(path)
        if path.is_dir() or is_mcap or path.suffix == ".db3":
            return RosbagsBag(path.parent if path.suffix == ".db3" else path, skip_damaged)
    except BadInput:
        raise
    except Exception as exc:  # any reader failure is one user-facing line
        raise _read_error(path, exc) from None
    raise BadInput(path, "not a recording (expected a rosbag2 folder, .mcap or .bag)")
