"""Container-level damage checks of robot recordings: which bytes cannot be read, and where.

The readers (rosbags, mcap) skip or stop at damaged bytes without saying so (rosbags' MCAP reader
skips zeroed records 9 bytes at a time and then loses the rest of the chunk), so a damaged
recording would convert to a few frames with no error. :func:`scan_recording` walks the file
structure itself, streaming one chunk / page at a time:

- MCAP: every chunk of the summary's chunk index: the chunk record, its CRC (when written), every
  record inside it, and the message index entries that point into it (messages lost = index
  entries that no longer point at a readable message);
- ROS 1 bags: the record sequence from the bag header to ``index_pos`` (a truncated bag ends
  inside a record, and its index is missing);
- sqlite3 rosbag2: the b-tree pages of every table and index, with their overflow chains.

Each :class:`Damage` names the file offset of the first unreadable byte and how much is lost.
"""

from __future__ import annotations

import heapq
import mmap
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
_MCAP_CHUNK, _MCAP_MESSAGE_INDEX, _MCAP_MESSAGE = 0x06, 0x07, 0x05
_MCAP_IN_CHUNK = {0x03, 0x04, 0x05}  # schema, channel, message


@dataclass(frozen=True)
class Damage:
    """An unreadable region of a recording file.

    path: the file. offset: first unreadable byte (file offset). unreadable_bytes: bytes from there
    that cannot be read (for a truncated file: up to its end). messages_lost: messages known to be
    unreadable (None: unknown). what: the structure that is broken.
    """

    path: Path
    offset: int
    unreadable_bytes: int
    messages_lost: int | None
    what: str

    def describe(self) -> str:
        lost = "" if self.messages_lost is None else f", {self.messages_lost} messages lost"
        return (f"{self.path.name}: damaged at byte {self.offset}: {self.unreadable_bytes} bytes unreadable"
                f"{lost} ({self.what})")

    def to_json(self) -> dict:
        return {"file": str(self.path), "offset": self.offset, "unreadable_bytes": self.unreadable_bytes,
                "messages_lost": self.messages_lost, "what": self.what}


def damage_error(damage: list[Damage], reader_failed: bool = False):
    """The BadInput for a damaged recording: the first region, and how many more there are.
    ``reader_failed``: the reader cannot get past the damage, so --allow-damaged cannot help."""
    from ..errors import BadInput

    hint = ("the reader cannot read past it (not even with --allow-damaged)" if reader_failed
            else "--allow-damaged converts what is readable")
    more = f" (+{len(damage) - 1} more damaged regions)" if len(damage) > 1 else ""
    return BadInput(damage[0].path, f"damaged recording: byte {damage[0].offset}: {damage[0].unreadable_bytes} "
                    f"bytes unreadable" + ("" if damage[0].messages_lost is None else
                                           f", {damage[0].messages_lost} messages lost")
                    + f" ({damage[0].what}){more}; {hint}")


def recording_files(path: str | Path) -> list[Path]:
    """The storage files of a recording: the file itself, or a rosbag2 folder's .mcap/.db3 files."""
    path = Path(path)
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3") and p.is_file())
    return [path] if path.is_file() else []


def scan_recording(path: str | Path) -> list[Damage]:
    """Every damaged region of every storage file of the recording ([] when it reads cleanly)."""
    out: list[Damage] = []
    for f in recording_files(path):
        if f.stat().st_size == 0:
            continue
        with open(f, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
            head = data[:16]
            if head.startswith(MCAP_MAGIC[:5]):
                out += _scan_mcap(f, data)
            elif head.startswith(ROS1_MAGIC[:8]):
                out += _scan_ros1(f, data)
            elif head.startswith(SQLITE_MAGIC):
                out += _scan_sqlite(f, data)
    return out


# ---- MCAP ---------------------------------------------------------------------------------------

def _u64(data, pos: int) -> int:
    return struct.unpack_from("<Q", data, pos)[0]


def _u32(data, pos: int) -> int:
    return struct.unpack_from("<I", data, pos)[0]


def _decompress(kind: str, raw: bytes, size: int) -> bytes:
    if kind == "":
        return raw
    if kind == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(raw, max_output_size=size)
    if kind == "lz4":
        import lz4.frame

        return lz4.frame.decompress(raw)
    raise ValueError(f"unknown chunk compression {kind!r}")


def _scan_mcap(path: Path, data) -> list[Damage]:
    from mcap.reader import make_reader

    size = len(data)
    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except Exception:  # a damaged footer or summary section
        summary = None
    if summary is None:
        end = _mcap_readable_prefix(data)
        return [Damage(path, end, size - end, None, "MCAP summary section missing or damaged "
                                                    "(truncated file?); its chunk index is gone")]
    out = []
    released = 0
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        expected = _mcap_index_entries(data, ci)
        damage = _mcap_chunk_damage(path, data, ci, set(summary.channels), expected)
        if damage is not None:
            out.append(damage)
        released = _release_pages(data, ci.chunk_start_offset + ci.chunk_length, released)
    return out


def _release_pages(data: mmap.mmap, upto: int, released: int) -> int:
    """Unmap the scanned pages of the file below byte ``upto`` from this process (they stay in the
    page cache): reading every chunk through the mapping otherwise kept the whole file resident,
    so the scan's peak RSS grew with the recording's size (+140 MB for a 140 MB bag). Returns the
    new released offset (page-aligned)."""
    end = upto // mmap.PAGESIZE * mmap.PAGESIZE
    if end <= released or not hasattr(mmap, "MADV_DONTNEED"):
        return released
    data.madvise(mmap.MADV_DONTNEED, released, end - released)
    return end


def _mcap_readable_prefix(data) -> int:
    """Offset just past the last complete top-level record (after the magic)."""
    pos, size = len(MCAP_MAGIC), len(data)
    while pos + 9 <= size:
        op, length = data[pos], _u64(data, pos + 1)
        if op == 0 or pos + 9 + length > size:
            break
        pos += 9 + length
    return pos


def _mcap_index_entries(data, ci) -> list[int]:
    """Offsets (into the uncompressed chunk records) of the messages the message index lists."""
    offsets = []
    for pos in ci.message_index_offsets.values():
        try:
            if data[pos] != _MCAP_MESSAGE_INDEX:
                continue
            array_len = _u32(data, pos + 9 + 2)
            base = pos + 9 + 2 + 4
            offsets += [_u64(data, base + 16 * k + 8) for k in range(array_len // 16)]
        except (IndexError, struct.error):
            continue
    return offsets


@dataclass
class _Chunk:
    """One MCAP chunk as read: where its records start in the file, the records (uncompressed),
    the message records found before any damage (record offset -> (channel id, log time ns,
    payload)), and the damage (None: whole chunk readable)."""

    records_start: int
    compressed: bool
    messages: dict[int, tuple[int, int, bytes]]
    damage: tuple[int, int, str] | None  # (file offset, unreadable bytes, what)


def _read_chunk(data, ci, channels: set[int]) -> _Chunk:
    start, length = ci.chunk_start_offset, ci.chunk_length
    if start + length > len(data) or data[start] != _MCAP_CHUNK or _u64(data, start + 1) != length - 9:
        return _Chunk(start, False, {}, (start, min(length, max(0, len(data) - start)), "MCAP chunk record header"))
    pos = start + 9 + 24
    crc, clen = _u32(data, pos), _u32(data, pos + 4)
    compression = bytes(data[pos + 8:pos + 8 + clen]).decode("utf-8", "replace")
    pos += 8 + clen
    rlen, records_start = _u64(data, pos), pos + 8
    try:
        records = _decompress(compression, bytes(data[records_start:records_start + rlen]), ci.uncompressed_size)
    except Exception as exc:  # corrupt compressed stream
        return _Chunk(records_start, True, {}, (records_start, rlen, f"MCAP chunk does not decompress "
                                                                     f"({exc.__class__.__name__})"))
    if crc and zlib.crc32(records) != crc:
        return _Chunk(records_start, bool(compression), {}, (records_start, rlen, "MCAP chunk CRC mismatch"))
    messages: dict[int, tuple[int, int, bytes]] = {}
    p, n = 0, len(records)
    while p < n:
        op = records[p]
        rl = _u64(records, p + 1) if p + 9 <= n else n
        if op not in _MCAP_IN_CHUNK or p + 9 + rl > n or (op == _MCAP_MESSAGE and (
                rl < 22 or struct.unpack_from("<H", records, p + 9)[0] not in channels)):
            at, size = (records_start + p, n - p) if not compression else (records_start, rlen)
            return _Chunk(records_start, bool(compression), messages, (at, size, "MCAP records inside a chunk"))
        if op == _MCAP_MESSAGE:
            cid = struct.unpack_from("<H", records, p + 9)[0]
            messages[p] = (cid, _u64(records, p + 9 + 6), records[p + 9 + 22:p + 9 + rl])
        p += 9 + rl
    return _Chunk(records_start, bool(compression), messages, None)


def _mcap_chunk_damage(path: Path, data, ci, channels: set[int], expected: list[int]) -> Damage | None:
    chunk = _read_chunk(data, ci, channels)
    lost = sum(1 for off in expected if off not in chunk.messages)
    if chunk.damage is None and not lost:
        return None
    at, size, what = chunk.damage or (chunk.records_start, 0, "MCAP message index points at no message")
    return Damage(path, at, size, lost if expected else None, what)


def readable_mcap_messages(files: list[Path], topics: set[str]) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time ns, payload) of every readable message on ``topics`` in the MCAP files,
    in log-time order, skipping damaged records (what ``--allow-damaged`` converts). Holds the
    messages of the chunks that overlap in time, like the readers do."""
    from mcap.reader import make_reader

    sources = []
    for f in files:
        with open(f, "rb") as fh:
            summary = make_reader(fh).get_summary()
        if summary is None:
            continue
        wanted = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in topics}
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.message_start_time):
            sources.append(_chunk_messages(f, ci, set(summary.channels), wanted))
    yield from heapq.merge(*sources, key=lambda m: m[1])


def _chunk_messages(path: Path, ci, channels: set[int], wanted: dict[int, str]) -> Iterator[tuple[str, int, bytes]]:
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
        chunk = _read_chunk(data, ci, channels)
    found = sorted((log, wanted[cid], payload) for cid, log, payload in chunk.messages.values() if cid in wanted)
    for log, topic, payload in found:
        yield topic, log, payload


# ---- ROS 1 --------------------------------------------------------------------------------------

def _ros1_fields(data, pos: int, header_len: int) -> dict[str, bytes]:
    fields, end = {}, pos + header_len
    while pos + 4 <= end:
        flen = _u32(data, pos)
        item = bytes(data[pos + 4:pos + 4 + flen])
        name, _, value = item.partition(b"=")
        fields[name.decode("latin-1")] = value
        pos += 4 + flen
    return fields


def _scan_ros1(path: Path, data) -> list[Damage]:
    size = len(data)
    pos = len(ROS1_MAGIC)
    try:
        hlen = _u32(data, pos)
        fields = _ros1_fields(data, pos + 4, hlen)
        index_pos = struct.unpack("<Q", fields["index_pos"])[0]
        pos += 4 + hlen
        pos += 4 + _u32(data, pos)
    except (KeyError, struct.error, IndexError):
        return [Damage(path, len(ROS1_MAGIC), size - len(ROS1_MAGIC), None, "ROS 1 bag header record")]
    if index_pos == 0:
        return [Damage(path, pos, size - pos, None, "ROS 1 bag is not indexed (recording was not closed)")]
    end = min(index_pos, size)
    chunks = 0
    while pos < end:
        try:
            hlen = _u32(data, pos)
            if pos + 4 + hlen + 4 > size:
                raise IndexError
            dlen = _u32(data, pos + 4 + hlen)
            if pos + 8 + hlen + dlen > size:
                raise IndexError
        except (IndexError, struct.error):
            break
        chunks += _ros1_fields(data, pos + 4, hlen).get("op") == b"\x05"
        pos += 8 + hlen + dlen
    if index_pos <= size and pos >= index_pos:
        return []
    missing = f"the index expected at byte {index_pos} is missing" if index_pos > size else "record overruns"
    return [Damage(path, pos, size - pos, None,
                   f"truncated ROS 1 bag: {chunks} complete chunks, then a record cut off at the end of the "
                   f"file ({size} bytes); {missing}")]


# ---- sqlite3 ------------------------------------------------------------------------------------

def _varint(data, pos: int) -> tuple[int, int]:
    value = 0
    for i in range(9):
        byte = data[pos + i]
        if i == 8:
            return (value << 8) | byte, pos + 9
        value = (value << 7) | (byte & 0x7F)
        if byte < 0x80:
            return value, pos + i + 1
    return value, pos + 9


def _scan_sqlite(path: Path, data) -> list[Damage]:
    import sqlite3

    page_size = struct.unpack_from(">H", data, 16)[0]
    page_size = 65536 if page_size == 1 else page_size
    usable = page_size - data[20]
    npages = len(data) // page_size
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro&immutable=1", uri=True)
        try:
            roots = [r for (r,) in con.execute("SELECT rootpage FROM sqlite_master WHERE rootpage > 0")]
        finally:
            con.close()
    except sqlite3.DatabaseError as exc:
        return [Damage(path, 0, page_size, None, f"sqlite3 schema page unreadable ({exc})")]
    bad: dict[int, str] = {}
    seen: set[int] = set()
    stack = [1] + roots
    while stack:
        page = stack.pop()
        if page in seen:
            continue
        seen.add(page)
        if not 1 <= page <= npages:
            continue
        try:
            _walk_page(data, page, page_size, usable, npages, stack, seen, bad)
        except (IndexError, struct.error):
            bad[page] = "b-tree page overruns"
    if not bad:
        return []
    first = min(bad)
    return [Damage(path, (first - 1) * page_size, len(bad) * page_size, None,
                   f"sqlite3 pages {sorted(bad)[:8]}{' ...' if len(bad) > 8 else ''} of {page_size} bytes: "
                   f"{bad[first]}")]


def _walk_page(data, page: int, page_size: int, usable: int, npages: int, stack: list[int],
               seen: set[int], bad: dict[int, str]) -> None:
    base = (page - 1) * page_size
    hdr = base + (100 if page == 1 else 0)
    flag = data[hdr]
    if flag not in (2, 5, 10, 13):
        bad[page] = f"not a b-tree page (type byte {flag})"
        return
    interior = flag in (2, 5)
    ncells = struct.unpack_from(">H", data, hdr + 3)[0]
    cells_at = hdr + (12 if interior else 8)
    if cells_at + 2 * ncells > base + usable:
        bad[page] = f"cell count {ncells} does not fit the page"
        return
    if interior:
        stack.append(_u32be(data, hdr + 8))
    index = flag in (2, 10)
    max_local = (usable - 12) * 64 // 255 - 23 if index else usable - 35
    min_local = (usable - 12) * 32 // 255 - 23
    for k in range(ncells):
        cell = base + struct.unpack_from(">H", data, cells_at + 2 * k)[0]
        if not cells_at < cell < base + usable:
            bad[page] = f"cell {k} points outside the page"
            return
        p = cell
        if interior:
            stack.append(_u32be(data, p))
            p += 4
            if flag == 5:
                continue  # table interior cells carry only a rowid
        payload, p = _varint(data, p)
        if flag == 13:
            _, p = _varint(data, p)
        if payload <= max_local:
            continue
        local = min_local + (payload - min_local) % (usable - 4)
        local = local if local <= max_local else min_local
        need = -(-(payload - local) // (usable - 4))
        nxt, prev = _u32be(data, p + local), page
        for i in range(need):
            if not 1 <= nxt <= npages:
                bad[prev] = f"overflow chain of a cell on page {page} broken after {i} of {need} pages"
                return
            seen.add(nxt)
            nxt, prev = _u32be(data, (nxt - 1) * page_size), nxt


def _u32be(data, pos: int) -> int:
    return struct.unpack_from(">I", data, pos)[0]
