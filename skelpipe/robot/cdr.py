"""A fast reader of ``sensor_msgs/msg/JointState`` in ROS 2 CDR, the bulk of a robot recording's
messages (100-1000 Hz per topic).

rosbags' generic deserialiser builds a message object field by field in Python (about 40 us a
message with its normalisation); a recording publishes the same joint names in every message, so
:class:`JointStateCdr` checks the names' bytes against the previous message's with one comparison
and reads the positions straight from the buffer. It only ever returns what rosbags would: the
first message of each topic is checked against the generic path, any message it cannot read
exactly (another byte order, new names, a short buffer) goes to the generic path (a message with
new names teaches the reader them), and a topic where the two ever disagree is never read fast
again.

CDR layout (XCDR1; alignment counted from the end of the 4-byte encapsulation header)::

    header.stamp.sec int32, header.stamp.nanosec uint32, header.frame_id string,
    name string[], position float64[], velocity float64[], effort float64[]

A string is a uint32 length (with its NUL) then its bytes; a sequence a uint32 count then its
items, float64 items aligned to 8.
"""

from __future__ import annotations

import struct

import numpy as np

#: encapsulation header of little-endian plain CDR (the ROS 2 default)
CDR_LE = b"\x00\x01"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
HEADER_BYTES = 4


def _align(offset: int, size: int) -> int:
    """``offset`` (bytes into the message, header included) rounded up to ``size`` (CDR alignment
    is counted from the end of the encapsulation header)."""
    body = offset - HEADER_BYTES
    return HEADER_BYTES + (body + size - 1) // size * size


def _string_end(raw: bytes, offset: int) -> int:
    offset = _align(offset, 4)
    return offset + 4 + _U32.unpack_from(raw, offset)[0]


def _float64_sequence(raw: bytes, offset: int) -> tuple[int, int, int]:
    """(count, offset of the first item, offset after the sequence)."""
    offset = _align(offset, 4)
    count = _U32.unpack_from(raw, offset)[0]
    start = _align(offset + 4, 8) if count else offset + 4
    return count, start, start + 8 * count


class JointStateCdr:
    """One topic's JointState reader: ``read(raw) -> (stamp_ns, names, position)`` or None when the
    message must take the generic path. ``names`` is the topic's list, shared between messages;
    ``position`` a fresh (n,) float64 array."""

    def __init__(self) -> None:
        self.names: list[str] | None = None
        self._names_bytes = b""
        self.trusted = True

    def read(self, raw: bytes) -> tuple[int, list[str], np.ndarray] | None:
        if not self.trusted or self.names is None or raw[:2] != CDR_LE:
            return None
        try:
            sec, nanosec = _STAMP.unpack_from(raw, HEADER_BYTES)
            names_at = _align(_string_end(raw, HEADER_BYTES + 8), 4)
            names_end = names_at + len(self._names_bytes)
            if raw[names_at:names_end] != self._names_bytes:
                return None
            count, start, end = _float64_sequence(raw, names_end)
            for _ in range(2):                         # velocity and effort: present and in bounds
                _, _, end = _float64_sequence(raw, end)
        except struct.error:
            return None
        if count != len(self.names) or end > len(raw):
            return None
        position = np.frombuffer(raw, "<f8", count, start).astype(np.float64)
        return sec * 1_000_000_000 + nanosec, self.names, position

    def learn(self, raw: bytes, stamp_ns: int, names: list[str], position: np.ndarray) -> None:
        """Take the topic's names from a message the generic path read (its first, or one whose
        names changed), and trust the fast path only if it reads that same message to the same
        values. A message whose positions do not match its names (malformed) teaches nothing."""
        if not self.trusted or raw[:2] != CDR_LE or self.names == list(names):
            return
        try:
            names_at = _align(_string_end(raw, HEADER_BYTES + 8), 4)
            end = names_at + 4
            for _ in range(_U32.unpack_from(raw, names_at)[0]):
                end = _string_end(raw, end)
            count = _float64_sequence(raw, end)[0]
        except struct.error:
            return
        if count != len(names):
            return
        self.names, self._names_bytes = list(names), bytes(raw[names_at:end])
        fast = self.read(raw)
        self.trusted = (fast is not None and fast[0] == stamp_ns and fast[1] == list(names)
                        and np.array_equal(fast[2], position, equal_nan=True))


__all__ = ["JointStateCdr"]
