"""Atomic file writes and episode frame reads, shared by the work area (:mod:`.work`) and
:mod:`.pack`. ``ds`` arguments are :class:`.work.Dataset` objects (only ``episode_dir`` is used)."""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import BadDataset

#: rows per parquet batch: frames buffered before a flush, and read per streamed batch
FRAME_BATCH = 256
#: the frame-table columns worth a dictionary: the per-episode constants. Every other column
#: (float vectors, timestamps, per-frame indices) is almost all distinct values, where parquet's
#: default dictionary attempt cost 7x the write time and left files 50 % larger (1,790 frames of a
#: bimanual episode: 124 -> 18 ms, 2.43 -> 1.59 MB; docs/benchmarks.md)
DICTIONARY_COLUMNS = ("episode_index", "task_index")


def frames_writer(path: Path, schema: pa.Schema) -> pq.ParquetWriter:
    """A parquet writer for frame tables (an episode's ``frames.parquet``, the packed ``data/``
    files): dictionary encoding only for :data:`DICTIONARY_COLUMNS`."""
    return pq.ParquetWriter(path, schema, use_dictionary=[c for c in DICTIONARY_COLUMNS if c in schema.names])


def atomic_write_text(path: Path, text: str) -> None:
    """Write a text file under a temporary name, fsync, then rename into place."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)  # only still there when something failed


def write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def _unreadable_frames(path: Path, exc: BaseException) -> BadDataset:
    text = " ".join(str(exc).split())[:160] or exc.__class__.__name__
    return BadDataset(path, f"episode frames unreadable ({text}); rerun the stage that made the episode")


def read_episode_frames(ds, key: str) -> pa.Table:
    """The episode's ``frames.parquet`` as one table; BadDataset if it is missing or corrupt.
    (``ParquetFile.read``: the table ``pq.read_table`` gives, without its dataset layer's
    1-5 ms per call, which a pack of 10^5 episodes pays 10^5 times.)"""
    path = ds.episode_dir(key) / "frames.parquet"
    try:
        return pq.ParquetFile(path).read()
    except (OSError, pa.ArrowException) as exc:
        raise _unreadable_frames(path, exc) from None


def iter_episode_batches(ds, key: str) -> Iterator[pa.RecordBatch]:
    """Stream the episode's frames in batches of ``FRAME_BATCH`` rows; BadDataset if corrupt."""
    path = ds.episode_dir(key) / "frames.parquet"
    try:
        yield from pq.ParquetFile(path).iter_batches(FRAME_BATCH)
    except (OSError, pa.ArrowException) as exc:
        raise _unreadable_frames(path, exc) from None
