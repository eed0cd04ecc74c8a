"""Corrupted recordings are never silent (issue 12): MCAP chunks with zeroed bytes, truncated ROS 1
bags and damaged sqlite3 rosbag2 files fail with one line naming the file, the byte offset and how
much is unreadable; ``--allow-damaged`` converts the readable part with a warning and the damage
in the sync report. Mutants are made from recordings written by the real writers (rosbags)."""

from __future__ import annotations

import json
import re
import shutil
import struct

import numpy as np
import pytest
from mcap.reader import make_reader

from skelpipe.robot.integrity import scan_recording
from skelpipe.robot.synth import SynthSpec, write_synthetic_bag

from .helpers import assert_one_line_exit_2, skelpipe


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    return {fmt: write_synthetic_bag(root / (fmt + (".bag" if fmt == "ros1" else "")),
                                     SynthSpec(duration_s=1.0, fmt=fmt)).path
            for fmt in ("ros2_mcap", "ros1", "ros2_sqlite3")}


def test_clean_recordings_scan_clean(bags):
    for path in bags.values():
        assert scan_recording(path) == []


def _message_offsets(mcap_path):
    """File offsets of the message records of the (uncompressed) first chunk, from its index."""
    with open(mcap_path, "rb") as f:
        summary = make_reader(f).get_summary()
    ci = summary.chunk_indexes[0]
    assert ci.compression == ""
    data = mcap_path.read_bytes()
    records_start = ci.chunk_start_offset + 9 + 24 + 8 + len(ci.compression) + 8
    offsets = []
    for pos in ci.message_index_offsets.values():
        n = struct.unpack_from("<I", data, pos + 11)[0] // 16
        offsets += [records_start + struct.unpack_from("<Q", data, pos + 15 + 16 * k + 8)[0] for k in range(n)]
    return sorted(offsets), ci


@pytest.mark.parametrize("zeroed", [256, 16384])
def test_mcap_with_zeroed_chunk_bytes(bags, tmp_path, zeroed):
    src = bags["ros2_mcap"]
    bag = tmp_path / "bag"
    shutil.copytree(src.parent, bag)
    mcap = bag / src.name
    offsets, ci = _message_offsets(mcap)
    at = offsets[len(offsets) // 2]                      # a message record in the middle of the chunk
    data = bytearray(mcap.read_bytes())
    data[at:at + zeroed] = bytes(zeroed)
    mcap.write_bytes(bytes(data))

    line = assert_one_line_exit_2(skelpipe("ingest-robot", bag, "-e", "fr3_xhand", "-o", tmp_path / "out", "-q"),
                                  str(mcap), f"byte {at}", "bytes unreadable", "messages lost")
    unreadable = int(re.search(r"(\d+) bytes unreadable", line).group(1))
    assert unreadable >= zeroed
    assert not (tmp_path / "out").exists()

    ok = skelpipe("ingest-robot", bag, "-e", "fr3_xhand", "-o", tmp_path / "out", "-q", "--allow-damaged")
    assert ok.returncode == 0, ok.stderr
    assert "damaged at byte" in ok.stderr and "warning:" in ok.stderr
    sync = json.loads((tmp_path / "out" / "meta" / "skelpipe.json").read_text())["episodes"][0]["meta"]["sync"]
    (damage,) = sync["damaged"]
    assert damage["offset"] == at and damage["unreadable_bytes"] == unreadable
    lost = damage["messages_lost"]
    assert 0 < lost <= len(offsets) and lost >= len([o for o in offsets if at <= o < at + zeroed])
    assert sync["frames_kept"] < 30


def test_truncated_ros1_bag(bags, tmp_path):
    data = bags["ros1"].read_bytes()
    for fraction in (0.3, 0.9):
        cut = tmp_path / f"cut{fraction}.bag"
        cut.write_bytes(data[: int(len(data) * fraction)])
        line = assert_one_line_exit_2(skelpipe("ingest-robot", cut, "-e", "fr3_xhand", "-o", tmp_path / "out", "-q"),
                                      str(cut), "truncated ROS 1 bag", "bytes unreadable", "index expected at byte")
        offset = int(re.search(r"byte (\d+):", line).group(1))
        unreadable = int(re.search(r"(\d+) bytes unreadable", line).group(1))
        assert offset + unreadable == cut.stat().st_size     # everything from the cut chunk on


def test_damaged_sqlite3_rosbag2(bags, tmp_path):
    src = bags["ros2_sqlite3"]
    for at, n in ((60000, 4096), (200000, 16384)):
        bag = tmp_path / f"bag{at}"
        shutil.copytree(src, bag)
        db3 = next(bag.glob("*.db3"))
        data = bytearray(db3.read_bytes())
        data[at:at + n] = bytes(n)
        db3.write_bytes(bytes(data))
        (damage,) = scan_recording(bag)
        page = 4096
        assert damage.offset % page == 0 and at - page < damage.offset < at + n
        assert damage.unreadable_bytes >= page
        assert_one_line_exit_2(skelpipe("ingest-robot", bag, "-e", "fr3_xhand", "-o", tmp_path / "out", "-q"),
                               str(db3), f"byte {damage.offset}", "bytes unreadable", "sqlite3 pages")


def test_scanning_a_recording_keeps_its_pages_off_the_resident_set(tmp_path):
    """The integrity scan reads every chunk through a memory map; the scanned pages are released
    as it goes, so peak RSS does not grow with the recording's size."""
    import subprocess
    import sys

    from mcap.writer import CompressionType, Writer

    bag = tmp_path / "big.mcap"
    rng = np.random.default_rng(0)
    with open(bag, "wb") as fh:
        w = Writer(fh, compression=CompressionType.NONE, chunk_size=1 << 20)
        w.start()
        sid = w.register_schema("raw", "jsonschema", b"{}")
        cid = w.register_channel("/blob", "json", sid)
        for k in range(60):                                                  # 60 MiB of chunks
            w.add_message(cid, log_time=k, publish_time=k, data=rng.bytes(1 << 20))
        w.finish()
    probe = ("import sys; from skelpipe.robot.integrity import scan_recording\n"
             "hwm = lambda: int([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1])\n"
             "before = hwm(); assert scan_recording(sys.argv[1]) == []; print((hwm() - before) // 1024)")
    grown_mib = int(subprocess.run([sys.executable, "-c", probe, str(bag)], capture_output=True, text=True,
                                   check=True).stdout.strip())
    assert grown_mib < 20, f"peak RSS grew {grown_mib} MiB while scanning a 60 MiB recording"
