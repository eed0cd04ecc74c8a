"""Content hashes: the identity key of an episode = hash(input content, stage config, version)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from . import __version__


def file_sha256(path: str | Path, chunk: int = 1 << 20) -> str:
    """sha256 hex digest of a file's bytes, or of every file under a folder (path-sorted)."""
    path = Path(path)
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        if path.is_dir():
            h.update(str(f.relative_to(path)).encode() + b"\0")
        with open(f, "rb") as fh:
            while block := fh.read(chunk):
                h.update(block)
    return h.hexdigest()


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def identity_key(input_hashes: list[str], config: Any, stage: str) -> str:
    """Episode identity: sha256 of the input contents, the stage config and the skelpipe version."""
    payload = canonical_json({"inputs": input_hashes, "config": config, "stage": stage,
                              "version": __version__})
    return hashlib.sha256(payload.encode()).hexdigest()
