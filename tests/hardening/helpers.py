"""Shared helpers of the hardening tests: run the real CLI in a subprocess, snapshot a dataset."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def skelpipe(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``skelpipe ARGS`` as a real subprocess (this tree's code, one thread)."""
    env = os.environ | {"OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "skelpipe.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=env)


def assert_one_line_exit_2(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """The command failed with exit 2 and exactly one non-warning line on stderr (no traceback)."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and not ln.startswith("warning:")
             and not ln.startswith("Corrupt JPEG")]
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def snapshot(root: Path) -> dict[str, object]:
    """Every file's bytes and every symlink's target under ``root`` (the lock file excepted)."""
    out: dict[str, object] = {}
    for p in sorted(Path(root).rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = ("link", os.readlink(p))
        elif p.is_file() and p.name != "lock":
            out[rel] = p.read_bytes()
    return out


def small_robot_dataset(tmp: Path, name: str = "robot", **spec) -> tuple[Path, Path]:
    """(dataset, bag): a 1 s synthetic FR3 + XHand ROS 2 MCAP ingested by the real CLI."""
    from skelpipe.robot.synth import SynthSpec, write_synthetic_bag

    truth = write_synthetic_bag(tmp / f"{name}_bag", SynthSpec(duration_s=1.0, **spec))
    out = tmp / name
    proc = skelpipe("ingest-robot", truth.path, "-e", "fr3_xhand", "-o", out, "-q", "-j", "1")
    assert proc.returncode == 0, proc.stderr
    return out, truth.path
