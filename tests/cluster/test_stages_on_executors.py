"""The real stages from the command line: ingest-robot and render-overlay through local,
datatrove and ray give byte-identical datasets, and a rerun does no work."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from skelpipe.robot.synth import SynthSpec, write_synthetic_bag

from .helpers import episode_mtimes, tree_digest

pytest.importorskip("datatrove", reason="the 'cluster' extra is not installed")
pytest.importorskip("ray", reason="the 'cluster' extra is not installed")

EXECUTORS = {
    "local": ["--workers", "1"],
    "datatrove": ["--executor", "datatrove", "--tasks", "2", "--workers", "2"],
    "ray": ["--executor", "ray", "--tasks", "3", "--workers", "2"],
}


def skelpipe(*args: str) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-m", "skelpipe.cli", *args, "--quiet"], capture_output=True, text=True,
                         env=os.environ | {"OMP_NUM_THREADS": "1"}, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return out


def test_ingest_and_overlay_are_byte_identical_on_every_executor(tmp_path):
    bags = [str(write_synthetic_bag(tmp_path / f"bag{i}", SynthSpec(duration_s=0.4, width=64, height=48,
                                                                     seed=i, drop_frames=())).path)
            for i in range(3)]
    digests = {}
    for name, flags in EXECUTORS.items():
        out = tmp_path / name
        skelpipe("ingest-robot", *bags, "--embodiment", "fr3_xhand", "--out", str(out), "--task", "wave", *flags)
        skelpipe("render-overlay", str(out), "--size", "32", *flags)
        digests[name] = tree_digest(out)
    assert any("overlay" in k for k in digests["local"]) and len(digests["local"]) >= 8
    assert digests["datatrove"] == digests["local"] and digests["ray"] == digests["local"]
    before = episode_mtimes(tmp_path / "datatrove")
    skelpipe("ingest-robot", *bags, "--embodiment", "fr3_xhand", "--out", str(tmp_path / "datatrove"), "--task", "wave",
             *EXECUTORS["datatrove"])
    assert episode_mtimes(tmp_path / "datatrove") == before
