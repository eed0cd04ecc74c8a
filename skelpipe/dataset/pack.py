"""Pack: assemble the LeRobot v3.0 layout from the finished episodes of the work area.

The new layout is built completely in ``.skelpipe/packs/<n>/`` and then made live by atomically
replacing the symlink ``.skelpipe/current``. ``DATASET/meta``, ``DATASET/data`` and
``DATASET/videos`` are fixed relative symlinks through ``current``, so a reader (or a crash at
any moment) sees either the previous dataset or the new one, never a mix. Packing re-muxes
videos (never re-encodes) and computes every timestamp from integer frame counts.

Memory is flat in the number of episodes. One pass over the episode records (fed by
:meth:`Dataset.packable_keys`) hashes the ``pack.json`` the pack would write, to skip a repeat
pack; a second pass reads the episodes in order and appends each one as it is read: its frames
to the open data parquet, its videos to the open mp4 of each video key (remuxed), its row to the
open ``meta/episodes`` file and its entries to ``meta/skelpipe.json`` and ``pack.json`` (streamed
exactly as ``json.dumps(indent=2)`` writes them). Every kind of file rolls over by size as
LeRobot v3 does (:class:`Files`): data and ``meta/episodes`` files at ``data_files_size_in_mb``,
videos at ``video_files_size_in_mb``, at most ``chunks_size`` files a chunk (and a data file at
:data:`DATA_FILES_MAX_EPISODES` episodes). Per episode only its key stays in memory (the episode
order); the rows of the ``meta/episodes`` file being filled are held until it is written (at most
its size limit of Arrow data, 100 MiB). Statistics are aggregated as the files fill: the pooled
keypoint statistics frame by frame; the other features' ``meta/stats.json`` entries and the
pooled keypoint (u, v, d) statistics of ``meta/skelpipe.json`` per ``meta/episodes`` file, then
merged file by file (:func:`_merged`): a dataset of one such file (up to ~7,000 episodes) gets
bit for bit the statistics of one aggregation over all episodes, a larger one the same up to
float64 rounding.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .. import __version__
from ..errors import BadDataset
from ..hashing import canonical_json
from ..keypoints import KEYPOINTS_FEATURE, validity_gate
from ..video import ConcatRemux
from .card import CARD_NAME, dataset_card
from .files import frames_writer, read_episode_frames, write_json
from .schema import (
    CHUNKS_SIZE,
    CODEBASE_VERSION,
    DATA_FILES_SIZE_IN_MB,
    DATA_PATH,
    DEFAULT_FEATURES,
    RGB_FEATURE,
    VIDEO_FILES_SIZE_IN_MB,
    VIDEO_PATH,
    data_path,
    episodes_path,
    info_features,
    video_path,
)
from .stats import KeypointStats, VectorStats, aggregate, aggregate_arrays, array_stats

if TYPE_CHECKING:
    from .work import Dataset

LIVE_DIRS = ("meta", "data", "videos")
MB = 1 << 20
#: MiB of Arrow data a ``meta/episodes`` file holds before the next one starts: LeRobot v3 rolls
#: the episodes metadata over at ``data_files_size_in_mb``, like the data files.
EPISODES_FILES_SIZE_IN_MB = DATA_FILES_SIZE_IN_MB

#: Episodes (row groups) a data file holds at most, besides its size limit: the parquet writer
#: keeps every row group's metadata in memory until the file closes (about 6 KiB each) and every
#: reader parses the footer (about 0.8 KiB each), so a 100 MB file of 10^4-10^5 tiny episodes
#: would cost hundreds of MiB; episodes of real length (a few hundred kB each and up) never reach it.
DATA_FILES_MAX_EPISODES = 10_000

#: ``progress(phase, done, total)``: episodes done of ``total`` in ``phase`` ("pack: check", then
#: "pack: write" unless the live pack is up to date)
Progress = Callable[[str, int, int], None]


def pandas_index_metadata(index: str, columns: list[tuple[str, str]]) -> dict[bytes, bytes]:
    """Schema metadata that makes pandas (and so lerobot) read column ``index`` as the index."""
    cols = [{"name": n, "field_name": n, "pandas_type": t, "numpy_type": "object" if t == "unicode" else t,
             "metadata": None} for n, t in columns]
    meta = {"index_columns": [index],
            "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                                "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": cols, "creator": {"library": "pyarrow", "version": pa.__version__},
            "pandas_version": "2.2.0"}
    return {b"pandas": json.dumps(meta).encode()}


class Files:
    """Where consecutive items go: (chunk, file) indices, rolled over as LeRobot v3 does.

    A file rolls over before it would pass ``limit_mb`` MiB (an item larger than the limit still
    gets a file of its own), or once it holds ``max_items`` items; a chunk holds at most
    ``CHUNKS_SIZE`` files; an item never spans two files.
    """

    def __init__(self, limit_mb: float, max_items: int | None = None):
        self.limit, self.max_items = limit_mb * MB, max_items
        self.chunk = self.file = 0
        self.used = self.items = 0  # bytes and items in the current file

    def place(self, size: int) -> tuple[int, int]:
        """(chunk, file) of the next item, ``size`` bytes."""
        if self.items and ((self.used > 0 and self.used + size > self.limit)
                           or (self.max_items is not None and self.items >= self.max_items)):
            self.file += 1
            self.used = self.items = 0
            if self.file >= CHUNKS_SIZE:
                self.chunk, self.file = self.chunk + 1, 0
        self.used += size
        self.items += 1
        return self.chunk, self.file


def current_pack(ds: Dataset) -> Path | None:
    link = ds.work / "current"
    return (ds.work / os.readlink(link)) if link.is_symlink() else None


def is_up_to_date(ds: Dataset) -> bool:
    """Whether the live pack holds exactly the finished episodes (its ``pack.json`` is the one a
    pack now would write), read in one streaming pass over the records."""
    live = current_pack(ds)
    if live is None:
        return False
    survey = _Survey(ds, None)
    survey.close(ds.packable_keys(survey.add))
    return _sha256_of(live / "pack.json") == survey.manifest_sha256


def pack(ds: Dataset, progress: Progress | None = None,
         episodes_file_mb: float = EPISODES_FILES_SIZE_IN_MB) -> bool:
    """Pack the finished episodes. Returns False when the live pack is already up to date.
    An episode that cannot be read is a BadDataset; the live dataset then stays as it was.

    progress: called after each episode of each phase (:data:`Progress`). episodes_file_mb: the
    size limit of a ``meta/episodes`` file, MiB of Arrow data (tests set a small one to roll it)."""
    survey = _Survey(ds, progress)
    keys = ds.packable_keys(survey.add)
    survey.close(keys)
    live = current_pack(ds)
    if live is not None and _sha256_of(live / "pack.json") == survey.manifest_sha256:
        _ensure_live_links(ds)
        return False
    packs = ds.work / "packs"
    packs.mkdir(exist_ok=True)
    number = 1 + max([int(p.name) for p in packs.iterdir() if p.name.isdigit()], default=0)
    build = packs / f"{number:06d}.building"
    shutil.rmtree(build, ignore_errors=True)
    build.mkdir()
    try:
        _build(ds, keys, survey, build, progress, episodes_file_mb)
    except BaseException:
        shutil.rmtree(build, ignore_errors=True)
        raise
    final = packs / f"{number:06d}"
    os.replace(build, final)
    tmp_link = ds.work / f"current.{number}.tmp"
    if tmp_link.is_symlink():
        tmp_link.unlink()
    os.symlink(os.path.join("packs", final.name), tmp_link)
    os.replace(tmp_link, ds.work / "current")  # the atomic switch
    _ensure_live_links(ds)
    for old in packs.iterdir():  # garbage-collect packs that are no longer live
        if old.name != final.name:
            shutil.rmtree(old, ignore_errors=True)
    return True


def _ensure_live_links(ds: Dataset) -> None:
    card = ds.root / CARD_NAME  # the dataset card; a card of the user's own is left alone
    if not card.exists() and not card.is_symlink():
        os.symlink(os.path.join(".skelpipe", "current", CARD_NAME), card)
    for name in LIVE_DIRS:
        link = ds.root / name
        target = os.path.join(".skelpipe", "current", name)
        if link.is_symlink():
            if os.readlink(link) == target:
                continue
            link.unlink()
        elif link.exists():
            raise BadDataset(link, "is a real folder; skelpipe keeps meta/, data/, videos/ as links to the live pack")
        os.symlink(target, link)


def _sha256_of(path: Path) -> str | None:
    try:
        with open(path, "rb") as fh:
            return hashlib.file_digest(fh, "sha256").hexdigest()
    except OSError:
        return None


# ---- streamed JSON -----------------------------------------------------------------------------

_STREAMED = "\0streamed list\0"


def _around(head: dict[str, Any], key: str) -> tuple[str, str]:
    """The text of ``json.dumps(head, indent=2) + "\\n"`` before and after the value of ``head[key]``
    (a top-level key, whose list :class:`_JsonList` writes)."""
    before, after = (json.dumps(head | {key: _STREAMED}, indent=2) + "\n").split(json.dumps(_STREAMED))
    return before, after


class _JsonList:
    """The items of a list that is the value of a top-level key, written one at a time exactly as
    ``json.dumps(obj, indent=2)`` writes them (its strings escape newlines, so indenting every
    line of an item's own dump nests it)."""

    def __init__(self, sink: Callable[[str], Any]):
        self.sink = sink
        self.count = 0

    def add(self, item: Any) -> None:
        text = json.dumps(item, indent=2).replace("\n", "\n    ")
        self.sink(("[\n    " if self.count == 0 else ",\n    ") + text)
        self.count += 1

    def close(self) -> None:
        self.sink("[]" if self.count == 0 else "\n  ]")


def _manifest_head(ds: Dataset) -> tuple[str, str]:
    """``pack.json`` (what a pack is made of, to skip repeat packs) around its episode list:
    canonical JSON re-read and dumped with indent 2; each episode is
    ``[key, identity, {video key: identity of the added video}]``, in order."""
    head = json.loads(canonical_json({"skelpipe_version": __version__, "spec": ds.spec.to_json(),
                                      "episodes": _STREAMED}))
    return _around(head, "episodes")


def _manifest_entry(ds: Dataset, key: str, record: dict[str, Any], videos: dict[str, dict]) -> Any:
    return json.loads(canonical_json([key, record["identity"],
                                      {v: _identity(videos[v]) for v in ds.spec.video_keys if v != RGB_FEATURE}]))


def pack_keys(path: Path) -> list[str]:
    """The episode keys of a ``pack.json``, in order ([] if it is unreadable), decoding one episode
    entry at a time (the whole manifest as Python objects would take ~0.4 KiB per episode)."""
    try:
        text = path.read_text()
        decoder, keys = json.JSONDecoder(), []
        i = text.index("[", text.index('"episodes":')) + 1
        while True:
            while text[i] in " \n\r\t,":
                i += 1
            if text[i] == "]":
                return keys
            entry, i = decoder.raw_decode(text, i)
            keys.append(entry[0])
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        return []


def _identity(video_record: dict[str, Any]) -> str | None:
    return video_record.get("identity") if isinstance(video_record, dict) else None


class _StreamedJson:
    """A JSON file of a head object whose top-level ``key`` is a list written item by item: items
    go to a part file, and :meth:`finish` writes head, list and tail under a temporary name and
    renames it into place (the head may be known only at the end)."""

    def __init__(self, path: Path, key: str):
        self.path, self.key = path, key
        self.part = path.with_name(f".{path.name}.part")
        self._fh: IO[str] = open(self.part, "w")
        self.items = _JsonList(self._fh.write)

    def finish(self, head: dict[str, Any]) -> None:
        self.items.close()
        self._fh.close()
        before, after = _around(head, self.key)
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        with open(tmp, "w") as out, open(self.part) as part:
            out.write(before)
            shutil.copyfileobj(part, out, 1 << 20)
            out.write(after)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, self.path)
        self.part.unlink()

    def discard(self) -> None:
        self._fh.close()
        self.part.unlink(missing_ok=True)


# ---- the survey: what to pack, and whether the live pack already holds it ------------------------

class _Survey:
    """One pass over the episode and video records, fed by :meth:`Dataset.packable_keys`.

    After :meth:`close`: manifest_sha256, of the ``pack.json`` this pack writes; video_keys, the
    packed videos (rgb, then each added video every episode has at one size); left_out, the added
    videos some episode lacks; video_sizes, (width, height) px of each packed video."""

    def __init__(self, ds: Dataset, progress: Progress | None):
        self.ds, self.progress = ds, progress
        self.added = [v for v in ds.spec.video_keys if v != RGB_FEATURE]
        self.digest = hashlib.sha256()
        before, self._after = _manifest_head(ds)
        self.digest.update(before.encode())
        self.items = _JsonList(lambda text: self.digest.update(text.encode()))
        self.files_ok = dict.fromkeys(self.added, True)
        self.sizes: dict[str, set] = {v: set() for v in self.added}
        self.first: dict[str, tuple] = {}
        self.total = len(ds.order()) if progress else 0

    def add(self, key: str, record: dict[str, Any]) -> None:
        ds = self.ds
        videos = {v: ds.video_record(key, v) for v in self.added}
        self.items.add(_manifest_entry(ds, key, record, videos))
        for v in self.added:
            self.files_ok[v] = self.files_ok[v] and ds.video_path(key, v).is_file()
            size = (videos[v].get("width"), videos[v].get("height"))
            if len(self.sizes[v]) < 2:
                self.sizes[v].add(size)
            self.first.setdefault(v, size)
        if self.progress:
            self.progress("pack: check", self.items.count, self.total)

    def close(self, keys: list[str]) -> None:
        if self.progress:
            self.progress("pack: check", len(keys), len(keys))
        self.items.close()
        self.digest.update(self._after.encode())
        self.manifest_sha256 = self.digest.hexdigest()
        spec = self.ds.spec
        packed = [v for v in self.added if keys and self.files_ok[v] and len(self.sizes[v]) == 1]
        self.video_keys = [RGB_FEATURE] + packed
        self.left_out = [v for v in self.added if keys and v not in packed]
        self.video_sizes = {RGB_FEATURE: (spec.image_width, spec.image_height)} | {v: self.first[v] for v in packed}


# ---- the files the pass appends to -------------------------------------------------------------

class _DataFiles:
    """``data/chunk-*/file-*.parquet``: one row group per episode, rolled over by the size of the
    episodes' ``frames.parquet``."""

    def __init__(self, out: Path):
        self.out = out
        self.files = Files(DATA_FILES_SIZE_IN_MB, DATA_FILES_MAX_EPISODES)
        self.where: tuple[int, int] | None = None
        self.writer: pq.ParquetWriter | None = None

    def add(self, table: pa.Table, size: int) -> tuple[int, int]:
        """Append one episode's ``table`` (its ``frames.parquet`` was ``size`` bytes); its (chunk, file)."""
        where = self.files.place(size)
        if where != self.where:
            self.close()
            path = self.out / data_path(*where)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = frames_writer(path, table.schema)
            self.where = where
        self.writer.write_table(table, row_group_size=max(table.num_rows, 1))
        return where

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


class _VideoFiles:
    """``videos/<key>/chunk-*/file-*.mp4`` of one video key: the episodes' mp4s remuxed one after
    the other, rolled over by their size, independently of the data files."""

    def __init__(self, out: Path, key: str, fps: int):
        self.out, self.key, self.fps = out, key, fps
        self.files = Files(VIDEO_FILES_SIZE_IN_MB)
        self.where: tuple[int, int] | None = None
        self.remux: ConcatRemux | None = None
        self.before = 0  # frames in the current file

    def add(self, path: Path, length: int) -> tuple[tuple[int, int], float, float]:
        """Append one episode's mp4 of ``length`` frames: (chunk, file), from and to timestamp (s)."""
        where = self.files.place(path.stat().st_size)
        if where != self.where:
            self.close()
            target = self.out / video_path(self.key, *where)
            target.parent.mkdir(parents=True, exist_ok=True)
            self.remux = ConcatRemux(target)
            self.where, self.before = where, 0
        count = self.remux.append(path)
        if count != length:
            raise BadDataset(path, f"video has {count} frames, episode has {length}")
        start = self.before
        self.before += count
        return where, start / self.fps, self.before / self.fps

    def close(self) -> None:
        if self.remux is not None:
            self.remux.close()
            self.remux = None


class _Column:
    """One numeric ``meta/episodes`` column of the file being filled: one value of a fixed
    ``shape`` per row (a scalar, or nested lists as LeRobot stores statistics), in a growing array."""

    def __init__(self, shape: tuple[int, ...], dtype: np.dtype):
        self.shape, self.data, self.n = shape, np.empty((16,) + shape, dtype), 0
        self.row_bytes = self._row_bytes()

    def append(self, value: Any, where: str) -> None:
        x = np.asarray(value)
        if x.shape != self.shape:
            raise BadDataset(where, f"statistic of shape {x.shape}, earlier episodes have {self.shape}")
        if x.dtype.kind == "f" and self.data.dtype.kind != "f":
            self.data = self.data.astype(np.float64)   # as Arrow infers a column of ints and floats
        if self.n == len(self.data):  # grow: only the rows so far are copied (and so made resident)
            grown = np.empty((2 * len(self.data),) + self.shape, self.data.dtype)
            grown[: self.n] = self.data
            self.data = grown
        self.data[self.n] = x
        self.n += 1

    def _row_bytes(self) -> int:
        """Arrow bytes of one row: the values plus each nesting level's int32 offsets."""
        out, lists = self.data.itemsize * int(np.prod(self.shape)), 1
        for d in self.shape:
            out += 4 * (lists + 1)
            lists *= d
        return out

    def arrow(self) -> pa.Array:
        """The rows as the Arrow array ``pa.array`` makes of the same values as Python lists."""
        values = self.data[: self.n]
        array = pa.array(values.reshape(-1))
        for level in reversed(range(len(self.shape))):
            lists = self.n * int(np.prod(self.shape[:level]))
            array = pa.ListArray.from_arrays(pa.array(np.arange(lists + 1, dtype=np.int32) * self.shape[level]), array)
        return array


_INT, _FLOAT = np.dtype(np.int64), np.dtype(np.float64)


class _EpisodesFiles:
    """``meta/episodes/chunk-*/file-*.parquet``: the rows of the file being filled, written (one
    ``pq.write_table``, as a single-file pack always did) when the next row would pass the size
    limit or at :meth:`finish`. A row's size is its Arrow size (values plus offsets), as
    LeRobot's writer measures a new row, so the rows held in memory stay within the limit (LeRobot
    adds the file's size on disk instead, which for well-compressed rows lets a file hold many
    times more rows than the limit in memory); a file's parquet is at most about that size.

    Per file, the statistics of each feature are aggregated over its rows (:func:`aggregate`)
    and the pooled keypoint (u, v, d) statistics combined (:meth:`KeypointStats.combine`); the
    rows are then dropped."""

    def __init__(self, out: Path, video_keys: list[str], feature_names: list[str], limit_mb: float):
        self.out, self.feature_names = out, feature_names
        self.files = Files(limit_mb)
        self.where: tuple[int, int] | None = None
        names = ["episode_index", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
                 "dataset_to_index"]
        for v in video_keys:
            names += [f"videos/{v}/chunk_index", f"videos/{v}/file_index", f"videos/{v}/from_timestamp",
                      f"videos/{v}/to_timestamp"]
        names += ["meta/episodes/chunk_index", "meta/episodes/file_index"]
        self.columns = {n: _Column((), _FLOAT if n.endswith("timestamp") else _INT) for n in names}
        self.tasks: list[str] = []
        self.stats: dict[str, list[str]] | None = None  # feature -> its statistics' names (first row)
        self.file_stats: dict[str, dict | None] = dict.fromkeys(feature_names)  # over the files so far
        self.file_keypoints: KeypointStats | None = None
        self._keypoints: list[KeypointStats] = []
        self.written = 0

    def add(self, row: dict[str, Any], task: str, stats: dict[str, dict], keypoints: KeypointStats,
            where: str) -> None:
        """One episode: ``row`` holds its scalar columns (not the meta/episodes indices), ``stats``
        per feature its statistics (``count`` (1,), the others of the feature's shape)."""
        missing = [n for n in self.feature_names if n not in stats]
        if missing:
            raise BadDataset(where, f"episode lacks the statistics of {', '.join(missing)}")
        if self.stats is None:
            self.stats = {n: list(stats[n]) for n in self.feature_names}
            for n, names in self.stats.items():
                for s in names:
                    value = np.asarray(stats[n][s])
                    self.columns[f"stats/{n}/{s}"] = _Column(value.shape, _INT if value.dtype.kind in "iub" else _FLOAT)
            self.row_bytes = sum(c.row_bytes for c in self.columns.values()) + 16  # + the task's bytes
        size = self.row_bytes + len(task.encode())
        placed = self.files.place(size)
        if placed != self.where:
            if self.where is not None:  # the file being filled is full
                self._flush()
            self.where = placed
        row = row | {"meta/episodes/chunk_index": placed[0], "meta/episodes/file_index": placed[1]}
        cols = self.columns
        for n in cols:
            if not n.startswith("stats/"):
                cols[n].append(row[n], where)
        for n in self.feature_names:
            for s in self.stats[n]:
                if s not in stats[n]:
                    raise BadDataset(where, f"episode lacks the statistic {s} of {n}")
                cols[f"stats/{n}/{s}"].append(stats[n][s], where)
        self.tasks.append(task)
        self._keypoints.append(keypoints)

    def _flush(self) -> None:
        """Write the file being filled and aggregate its statistics."""
        arrays: dict[str, pa.Array] = {}
        for n, col in self.columns.items():
            arrays[n] = col.arrow()
            if n == "episode_index":
                arrays["tasks"] = pa.array([[t] for t in self.tasks], pa.list_(pa.string()))
        path = self.out / episodes_path(*self.where)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(arrays), path)
        rows = len(self.tasks)
        if rows:
            for n in self.feature_names:
                names = self.stats[n]
                if not names:  # a feature without statistics
                    self.file_stats[n] = {}
                    continue
                counts = self.columns[f"stats/{n}/count"].data[:rows, 0].astype(np.float64)
                arr = {s: self.columns[f"stats/{n}/{s}"].data[:rows].astype(np.float64, copy=False)
                       for s in names if s != "count"}
                self.file_stats[n] = _merged(self.file_stats[n], aggregate_arrays(counts, arr), aggregate)
            self.file_keypoints = _merged(self.file_keypoints, KeypointStats.combine(self._keypoints),
                                          KeypointStats.combine)
        for col in self.columns.values():
            col.n = 0
        self.tasks, self._keypoints = [], []
        self.written += 1

    def finish(self) -> tuple[dict[str, dict], KeypointStats]:
        """Write the last file; the statistics of every feature and the pooled keypoint
        statistics over all episodes."""
        if self.where is None:  # no episode: an empty file 0
            self.where = (0, 0)
        if self.tasks or not self.written:
            self._flush()
        if self.file_keypoints is None:  # no episode
            return {}, KeypointStats.combine([])
        return dict(self.file_stats), self.file_keypoints


def _merged(running: Any, part: Any, combine: Callable[[list], Any]) -> Any:
    """The statistics of the episodes of the ``meta/episodes`` files so far, given those of the
    files before (``running``, None for none) and of the next one (``part``): the first file's as
    they are (so a dataset of one file has the statistics of one aggregation over all its
    episodes, bit for bit), then each next file merged in with the same formulas (``combine`` of
    the two: min of mins, max of maxes, count-weighted means, the parallel variance), which equals
    the one-step aggregation up to float64 rounding. Memory: one part, whatever the file count."""
    return part if running is None else combine([running, part])


# ---- the pass ----------------------------------------------------------------------------------

def _build(ds: Dataset, keys: list[str], survey: _Survey, out: Path, progress: Progress | None,
           episodes_file_mb: float) -> None:
    spec, fps = ds.spec, ds.spec.fps
    video_keys = survey.video_keys
    if survey.left_out:
        from ..progress import warn

        for vkey in survey.left_out:
            warn(f"{ds.root}: {vkey} is missing or differs in size for some episodes and is left out of the "
                 "pack; run the stage that makes it again (e.g. skelpipe render-overlay)")
    added = [v for v in spec.video_keys if v != RGB_FEATURE]
    feature_names = [f.key for f in spec.vector_features] + list(video_keys) + list(DEFAULT_FEATURES)
    (out / "meta").mkdir()
    tasks: dict[str, int] = {}
    pooled_keypoints = VectorStats(len(validity_gate()), validity_gate())  # valid-only, over every frame
    data = _DataFiles(out)
    videos = {v: _VideoFiles(out, v, fps) for v in video_keys}
    episodes = _EpisodesFiles(out, video_keys, feature_names, episodes_file_mb)
    meta_episodes = _StreamedJson(out / "meta" / "skelpipe.json", "episodes")
    with _manifest_file(ds, out / "pack.json") as manifest:
        try:
            frames = 0
            for ep, key in enumerate(keys):
                record = ds.record(key)
                added_videos = {v: ds.video_record(key, v) for v in added}
                manifest.add(_manifest_entry(ds, key, record, added_videos))
                T = int(record["length"])
                table = read_episode_frames(ds, key)
                if table.num_rows != T:
                    raise BadDataset(ds.episode_dir(key), f"frames.parquet has {table.num_rows} rows, episode.json says {T}")
                task = record["task"]
                tasks.setdefault(task, len(tasks))
                frame_index = np.arange(T, dtype=np.int64)
                defaults = {
                    "timestamp": (frame_index / fps).astype(np.float32),
                    "frame_index": frame_index,
                    "episode_index": np.full(T, ep, dtype=np.int64),
                    "index": frames + frame_index,
                    "task_index": np.full(T, tasks[task], dtype=np.int64),
                }
                for name, col in defaults.items():
                    table = table.append_column(name, pa.array(col))
                pooled_keypoints.add_many(
                    np.asarray(table.column(KEYPOINTS_FEATURE).combine_chunks().flatten()).reshape(T, -1))
                chunk, file = data.add(table, (ds.episode_dir(key) / "frames.parquet").stat().st_size)
                row: dict[str, Any] = {"episode_index": ep, "length": T, "data/chunk_index": chunk,
                                       "data/file_index": file, "dataset_from_index": frames,
                                       "dataset_to_index": frames + T}
                for vkey, files in videos.items():
                    (vchunk, vfile), start, end = files.add(ds.video_path(key, vkey), T)
                    row |= {f"videos/{vkey}/chunk_index": vchunk, f"videos/{vkey}/file_index": vfile,
                            f"videos/{vkey}/from_timestamp": start, f"videos/{vkey}/to_timestamp": end}
                stats = dict(record["stats"])
                for vkey in video_keys:
                    if vkey != RGB_FEATURE:
                        stats[vkey] = added_videos[vkey].get("stats", {})
                stats.update(timestamp=_frame_stats(T, fps)[0], frame_index=_frame_stats(T, fps)[1],
                             episode_index=array_stats(defaults["episode_index"]), index=array_stats(defaults["index"]),
                             task_index=array_stats(defaults["task_index"]))
                episodes.add(row, task, stats, KeypointStats.from_json(record["keypoint_stats"]),
                             str(ds.episode_dir(key) / "episode.json"))
                meta = dict(record["meta"])
                for vkey in video_keys:
                    if vkey != RGB_FEATURE:
                        meta.update(added_videos[vkey].get("meta", {}))
                meta_episodes.items.add({"episode_index": ep, "key": key, "identity": record["identity"],
                                         "task": task, "length": record["length"], "meta": meta,
                                         "videos": {v: _identity(added_videos[v]) for v in video_keys
                                                    if v != RGB_FEATURE}})
                frames += T
                if progress:
                    progress("pack: write", ep + 1, len(keys))
            data.close()
            for files in videos.values():
                files.close()
            feature_stats, keypoint_stats = episodes.finish()
        except BaseException:
            meta_episodes.discard()
            raise
    if manifest.sha256 != survey.manifest_sha256:
        raise BadDataset(ds.work / "episodes", "episodes changed while they were packed; pack again")

    # ---- tasks, stats, info, skelpipe metadata ---------------------------------------------------
    tasks_table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                            "task": pa.array(list(tasks), pa.string())})
    tasks_table = tasks_table.replace_schema_metadata(
        pandas_index_metadata("task", [("task_index", "int64"), ("task", "unicode")]))
    pq.write_table(tasks_table, out / "meta" / "tasks.parquet")

    if keys:
        feature_stats[KEYPOINTS_FEATURE] = pooled_keypoints.result()
    write_json(out / "meta" / "stats.json", feature_stats)

    n_eps = len(keys)
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": spec.robot_type,
        "total_episodes": n_eps,
        "total_frames": frames,
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": int(fps),
        "splits": {"train": f"0:{n_eps}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": info_features(spec, survey.video_sizes),
    }
    write_json(out / "meta" / "info.json", info)
    (out / CARD_NAME).write_text(dataset_card(info, spec.kind))
    meta_episodes.finish({"skelpipe_version": __version__, "kind": spec.kind, "spec": spec.to_json(),
                          "keypoint_stats": keypoint_stats.to_json(), "episodes": None})
    if not keys:  # an empty dataset still has the folders readers expect
        (out / "data").mkdir(exist_ok=True)
        (out / "videos").mkdir(exist_ok=True)


@lru_cache(maxsize=256)
def _frame_stats(length: int, fps: int) -> tuple[dict[str, list], dict[str, list]]:
    """Statistics of the ``timestamp`` and ``frame_index`` columns of an episode of ``length``
    frames (the same for every episode of that length; callers do not modify them)."""
    frame_index = np.arange(length, dtype=np.int64)
    return array_stats((frame_index / fps).astype(np.float32)), array_stats(frame_index)


class _ManifestFile:
    """``pack.json`` written entry by entry (temporary name, renamed by :func:`_manifest_file`),
    hashed as it is written."""

    def __init__(self, fh: IO[str], before: str):
        self.fh, self.digest = fh, hashlib.sha256()
        self.items = _JsonList(self.write)
        self.write(before)

    def write(self, text: str) -> None:
        self.fh.write(text)
        self.digest.update(text.encode())

    def add(self, entry: Any) -> None:
        self.items.add(entry)

    @property
    def sha256(self) -> str:
        return self.digest.hexdigest()


@contextmanager
def _manifest_file(ds: Dataset, path: Path) -> Iterator[_ManifestFile]:
    before, after = _manifest_head(ds)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w") as fh:
            manifest = _ManifestFile(fh, before)
            yield manifest
            manifest.items.close()
            manifest.write(after)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
