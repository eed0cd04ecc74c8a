"""lift-human memory is flat in clip length (issue 12: peak RSS grew ~0.65 MB per frame, 2.4 GB at
3,232 frames): the state retained per frame is bounded. Real MediaPipe on long clips made by
looping the bundled real clip forwards and backwards with PyAV; each run is a fresh subprocess
whose peak RSS is compared."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from skelpipe.video import VideoWriter, iter_frames

pytest.importorskip("mediapipe")
pytest.importorskip("hand_tracking")

#: Allowed peak-RSS growth per extra frame (the detections, keypoints and stats are ~20 kB/frame).
MAX_BYTES_PER_FRAME = 64 * 1024

RUN = """
import json, resource, sys
from pathlib import Path
from skelpipe.stages.lift_human import HandSize, LiftHumanConfig, run_lift_human
r = run_lift_human(LiftHumanConfig(clips=(Path(sys.argv[1]),), out=Path(sys.argv[2]), hand_size=HandSize(0.18, 0.18),
                        quiet=True, workers=1))
print(json.dumps({"frames": r.episodes[0].report["frames"],
                  "peak_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))
"""


def looped_clip(path, frames: int):
    """The bundled clip (640x360) played forwards, backwards, forwards ... for ``frames`` frames."""
    from skelpipe.stages.lift_human import demo_clip

    source = list(iter_frames(demo_clip()))
    order = [i for k in range(frames // len(source) + 1)
             for i in (range(len(source)) if k % 2 == 0 else range(len(source) - 1, -1, -1))][:frames]
    with VideoWriter(path, 640, 360, 25) as vw:
        for i in order:
            vw.write(source[i])
    return path


def peak(tmp_path, frames: int) -> int:
    clip = looped_clip(tmp_path / f"clip{frames}.mp4", frames)
    proc = subprocess.run([sys.executable, "-c", RUN, str(clip), str(tmp_path / f"ds{frames}")], capture_output=True,
                          text=True, timeout=600, env=os.environ | {"OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["frames"] == frames
    return out["peak_bytes"]


def test_lift_human_peak_memory_is_flat_in_clip_length(tmp_path):
    short, long = 100, 500
    grow = peak(tmp_path, long) - peak(tmp_path, short)
    per_frame = grow / (long - short)
    assert per_frame < MAX_BYTES_PER_FRAME, f"{per_frame / 1024:.0f} kB retained per frame"
