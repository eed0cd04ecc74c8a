"""The real stages from the command line: ingest-robot, render-overlay (also ``--shard``) and
encode through local, datatrove and ray give byte-identical datasets and caches, and a rerun does
no work."""

from __future__ import annotations

import hashlib
import os
import shutil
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


def skelpipe(*args: str, quiet: bool = True) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-m", "skelpipe.cli", *args, *(["--quiet"] if quiet else [])],
                         capture_output=True, text=True,
                         env=os.environ | {"OMP_NUM_THREADS": "1"}, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return out


def test_ingest_and_overlay_are_byte_identical_on_every_executor(tmp_path):
    bags = [str(write_synthetic_bag(tmp_path / f"bag{i}", SynthSpec(duration_s=0.4, width=64, height=48,
                                                                     seed=i, drop_frames=())).path)
            for i in range(3)]
    digests, summaries = {}, {}
    for name, flags in EXECUTORS.items():
        out = tmp_path / name
        log = skelpipe("ingest-robot", *bags, "--embodiment", "fr3_xhand", "--out", str(out), "--task", "wave", *flags,
                       quiet=False).stderr
        summaries[name] = sorted(line for line in log.splitlines() if "frames" in line and ": " in line)
        skelpipe("render-overlay", str(out), "--size", "32", *flags)
        digests[name] = tree_digest(out)
    assert any("overlay" in k for k in digests["local"]) and len(digests["local"]) >= 8
    assert digests["datatrove"] == digests["local"] and digests["ray"] == digests["local"]
    # each recording's sync summary reaches the user from the executors' ranks as from the pool
    assert len(summaries["local"]) == 3 and summaries["datatrove"] == summaries["ray"] == summaries["local"]
    before = episode_mtimes(tmp_path / "datatrove")
    skelpipe("ingest-robot", *bags, "--embodiment", "fr3_xhand", "--out", str(tmp_path / "datatrove"), "--task", "wave",
             *EXECUTORS["datatrove"])
    assert episode_mtimes(tmp_path / "datatrove") == before


def cache_digest(dataset) -> dict[str, str]:
    """sha256 of every cache entry (latents and prompt embeddings) of ``dataset``."""
    root = dataset / ".skelpipe" / "cache"
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*.safetensors"))}


def test_overlay_shards_and_encode_on_every_executor_give_the_same_bytes(tmp_path):
    bags = [str(write_synthetic_bag(tmp_path / f"bag{i}", SynthSpec(duration_s=0.4, width=64, height=48,
                                                                     seed=i, drop_frames=())).path)
            for i in range(3)]
    local = tmp_path / "local"
    skelpipe("ingest-robot", *bags, "--embodiment", "fr3_xhand", "--out", str(local), "--task", "wave", "-j", "1")
    sharded = tmp_path / "sharded"
    shutil.copytree(local, sharded, symlinks=True)
    skelpipe("render-overlay", str(local), "--size", "32", "-j", "1")
    for shard in ("1/2", "0/2"):                        # shards finish in any order; `pack` assembles
        skelpipe("render-overlay", str(sharded), "--size", "32", "--shard", shard)
    skelpipe("pack", str(sharded), quiet=False)
    assert tree_digest(sharded) == tree_digest(local) and any("overlay" in k for k in tree_digest(local))

    encode = ("encode", str(local), "--preset", "tiny", "--vae", "tiny")
    out = skelpipe(*encode, "-j", "1", quiet=False)
    reference = cache_digest(local)
    assert len(reference) == 4 and "3 of 3 episodes encoded" in out.stderr  # 3 episodes + 1 prompt
    for flags in (["-j", "2"], ["--shard", "0/2"], EXECUTORS["datatrove"], EXECUTORS["ray"]):
        shutil.rmtree(local / ".skelpipe" / "cache")
        skelpipe(*encode, *flags)
        if flags[0] == "--shard":                           # episodes 0 and 2; the other shard adds 1
            assert len(cache_digest(local)) == 3
            skelpipe(*encode, "--shard", "1/2")
        assert cache_digest(local) == reference, flags
    assert "0 of 3 episodes encoded (3 cached)" in skelpipe(*encode, quiet=False).stderr
