"""Reproducible outputs (issue 12): no wall-clock timings inside the dataset, encoder and decoder
threads pinned (same bytes on 1 core or all of them, any --workers), and the dataset frame rate
estimated over all recordings rather than from the first one."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from skelpipe.robot.synth import SynthSpec, write_synthetic_bag
from skelpipe.video import VideoWriter, iter_frames

from .helpers import skelpipe, snapshot


def _two_clips(tmp_path):
    from skelpipe.stages.lift_human import demo_clip

    frames = list(iter_frames(demo_clip(), count=40))
    clips = []
    for k, order in enumerate((frames, frames[::-1])):
        clip = tmp_path / f"clip{k}.mp4"
        with VideoWriter(clip, 640, 360, 25) as vw:
            for f in order:
                vw.write(f)
        clips.append(clip)
    return clips


def _lift(clips, out, workers: int, cores: set[int]):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "skelpipe.cli", "lift-human", *map(str, clips), "-o", str(out), "--hand-size",
           "0.18", "-q", "-j", str(workers)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                          preexec_fn=lambda: os.sched_setaffinity(0, cores))
    assert proc.returncode == 0, proc.stderr[-2000:]


def _dataset_bytes(root):
    """The dataset's files by content (pack folder numbers aside)."""
    snap = snapshot(root)
    return {k.replace(k.split("/")[2], "N") if k.startswith(".skelpipe/packs/") else k: v
            for k, v in snap.items() if not k.startswith(".skelpipe/current") and k != ".skelpipe/workers.lock"}


def test_lift_human_bytes_do_not_depend_on_workers_or_cores(tmp_path):
    pytest.importorskip("mediapipe")
    pytest.importorskip("hand_tracking")
    clips = _two_clips(tmp_path)
    all_cores = os.sched_getaffinity(0)
    _lift(clips, tmp_path / "a", 1, {min(all_cores)})
    _lift(clips, tmp_path / "b", 2, all_cores)
    a, b = _dataset_bytes(tmp_path / "a"), _dataset_bytes(tmp_path / "b")
    assert sorted(a) == sorted(b)
    differ = [k for k in a if a[k] != b[k]]
    assert differ == []
    meta = json.loads((tmp_path / "a" / "meta" / "skelpipe.json").read_text())
    for ep in meta["episodes"]:
        assert "timing_s" not in ep["meta"]["lift_report"]
        assert ep["meta"]["lift_report"]["frames"] == 40


def test_dataset_fps_is_robust_to_a_first_recording_with_dropped_frames(tmp_path):
    # the first recording lost every other frame of its first 20 (a 30 Hz camera): its first
    # stamps alone say 15 frames/s; pooled over it and two clean recordings the rate is 30
    dropped = tuple(range(1, 21, 2))
    bags = [write_synthetic_bag(tmp_path / f"b{k}", SynthSpec(duration_s=1.0, drop_frames=dropped if k == 0 else (),
                                                               seed=k)).path for k in range(3)]
    out = tmp_path / "out"
    proc = skelpipe("ingest-robot", *bags, "-e", "fr3_xhand", "-o", out, "-q", "-j", "1")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "meta" / "info.json").read_text())["fps"] == 30


def test_identical_frames_encode_to_identical_bytes_every_time(tmp_path):
    """x264's AVX-512 paths gave one differing packet in about 1 of 100 encodes of this clip in one
    process (heap-dependent); skelpipe.video leaves them out. 300 encodes, one hash."""
    import hashlib

    digests = set()
    for k in range(300):
        _heap_noise = [np.random.default_rng(k).bytes(1000 + 40_000 * (k % 7)) for _ in range(k % 5)]
        path = tmp_path / "clip.mp4"
        with VideoWriter(path, 64, 48, 30) as w:
            for i in range(12):
                rgb = np.empty((48, 64, 3), np.uint8)
                rgb[:] = ((8 * i + 40) % 256, 128, 255 - (8 * i) % 256)
                w.write(rgb)
        digests.add(hashlib.sha256(path.read_bytes()).hexdigest())
    assert len(digests) == 1
