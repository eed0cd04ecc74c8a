"""The dataset's work area (``DATASET/.skelpipe/``): one finished folder per episode.

Layout::

    .skelpipe/dataset.json          schema version, skelpipe version, DatasetSpec
    .skelpipe/order.json            episode keys in episode-index order
    .skelpipe/episodes/<key>/       a finished episode (renamed into place when complete):
        episode.json                identity, task, length, per-episode metadata, stats
        frames.parquet              the vector features, one row per frame
        <video_key>.mp4             one video per video feature, frame i at PTS i / fps
        <video_key>.json            identity of a video added by a later stage (e.g. overlay)
    .skelpipe/tmp/                  episodes in progress (deleted on failure / next run)
    .skelpipe/packs/<id>/           packed v3 layouts; ``current`` links the live one

Workers only ever create ``tmp/<unique>`` folders and rename them into ``episodes/``; only the
main process writes ``dataset.json`` and ``order.json``.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .. import __version__
from ..errors import BadDataset, BadInput, SkelpipeError
from ..keypoints import KEYPOINTS_FEATURE, from_flat, valid_points, validity_gate
from ..threads import Sink, prefetch
from ..video import VideoWriter
from .files import FRAME_BATCH, frames_writer, write_json
from .pack import EPISODES_FILES_SIZE_IN_MB, Progress, current_pack, pack, pack_keys
from .schema import RGB_FEATURE, SCHEMA_VERSION, WORK_DIR, DatasetSpec, Feature
from .stats import ImageStats, KeypointStats, VectorStats

IMAGES_IN_FLIGHT = 4        # images queued for the encoder thread (frames)
BURST_BUFFER_BYTES = 64 << 20  # at most this much of queued images for a caller that emits in bursts
_PA_TYPES = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64()}


def vector_schema(features: Iterable[Feature]) -> pa.Schema:
    """Arrow schema of vector features: fixed-size lists, or plain scalars for shape (1,)
    (as LeRobot / HF datasets store them)."""
    return pa.schema([(f.key, _PA_TYPES[f.dtype] if f.shape == (1,) else pa.list_(_PA_TYPES[f.dtype], f.shape[0]))
                      for f in features])


class Dataset:
    """A skelpipe dataset folder: the work area plus the packed LeRobot v3 layout."""

    def __init__(self, root: Path, spec: DatasetSpec):
        self.root = Path(root)
        self.spec = spec

    # ---- opening -------------------------------------------------------------------------
    @property
    def work(self) -> Path:
        return self.root / WORK_DIR

    @staticmethod
    def is_dataset(root: Path) -> bool:
        return (Path(root) / WORK_DIR / "dataset.json").is_file()

    @staticmethod
    def open(root: str | Path) -> Dataset:
        """Open an existing dataset; BadDataset if the folder is not one or has another version."""
        root = Path(root)
        marker = root / WORK_DIR / "dataset.json"
        if not root.exists():
            raise BadDataset(root, "dataset folder not found")
        if not marker.is_file():
            if (root / "meta" / "info.json").is_file():
                raise BadDataset(root, "is a LeRobot dataset not written by skelpipe (no .skelpipe/dataset.json)")
            raise BadDataset(root, "is not a skelpipe dataset (no .skelpipe/dataset.json)")
        try:
            obj = json.loads(marker.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise BadDataset(marker, f"unreadable dataset description ({exc.__class__.__name__})") from None
        if obj.get("schema_version") != SCHEMA_VERSION:
            raise BadDataset(root, f"dataset schema version {obj.get('schema_version')!r}; "
                                   f"this skelpipe reads version {SCHEMA_VERSION}")
        return Dataset(root, DatasetSpec.from_json(obj["spec"]))

    @staticmethod
    def create_or_open(root: str | Path, spec: DatasetSpec) -> Dataset:
        """Create a new dataset, or open an existing one whose spec matches ``spec``."""
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise BadDataset(root, "output exists and is not a folder")
        if Dataset.is_dataset(root):
            ds = Dataset.open(root)
            diff = ds.spec.differences(spec)
            if diff:
                raise BadDataset(root, "existing dataset has a different schema (" + "; ".join(diff) + ")")
            return ds
        if root.exists() and any(root.iterdir()):
            raise BadDataset(root, "output folder exists, is not empty and is not a skelpipe dataset")
        (root / WORK_DIR / "episodes").mkdir(parents=True, exist_ok=True)
        ds = Dataset(root, spec)
        ds._write_description()
        write_json(ds.work / "order.json", [])
        return ds

    def _write_description(self) -> None:
        write_json(self.work / "dataset.json", {
            "format": "skelpipe-dataset", "schema_version": SCHEMA_VERSION,
            "skelpipe_version": __version__, "spec": self.spec.to_json()})

    # ---- episodes ------------------------------------------------------------------------
    def order(self) -> list[str]:
        path = self.work / "order.json"
        return json.loads(path.read_text()) if path.is_file() else []

    def register(self, keys: Iterable[str]) -> None:
        """Append unseen episode keys to the episode order (main process only)."""
        order = self.order()
        seen = set(order)  # sets: linear in the episode count (10^5 episodes, docs/scaling.md)
        new = [k for k in dict.fromkeys(keys) if k not in seen]
        if new:
            write_json(self.work / "order.json", order + new)

    def episode_dir(self, key: str) -> Path:
        return self.work / "episodes" / key

    def record(self, key: str) -> dict[str, Any] | None:
        """The finished episode's ``episode.json``, or None."""
        path = self.episode_dir(key) / "episode.json"
        try:
            return json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return None

    def is_done(self, key: str, identity: str) -> bool:
        rec = self.record(key)
        return rec is not None and rec.get("identity") == identity

    def done_keys(self) -> list[str]:
        """Keys in episode order whose episodes are finished."""
        return [k for k in self.order() if self.record(k) is not None]

    def packable_keys(self, each: Callable[[str, dict[str, Any]], None] | None = None) -> list[str]:
        """Keys in episode order whose episodes are finished, for packing: an episode folder
        whose ``episode.json`` is unreadable or incomplete is a BadDataset (never silently left
        out), and so is an episode of the live pack that is no longer finished. ``each(key,
        record)`` is called for every packable episode, in order, with its parsed ``episode.json``
        (so a caller that needs the records reads them once)."""
        keys = []
        for key in self.order():
            folder = self.episode_dir(key)
            if not folder.exists():
                continue  # registered, not finished yet (e.g. another shard's)
            rec = self.record(key)
            missing = [f for f in ("identity", "task", "length", "stats", "keypoint_stats", "meta")
                       if not isinstance(rec, dict) or f not in rec]
            if missing:
                what = "unreadable" if rec is None else f"lacks {', '.join(missing)}"
                raise BadDataset(folder / "episode.json", f"episode record {what}; refusing to pack a dataset "
                                 "with an episode it cannot read (rerun the stage that made it, or delete the folder)")
            keys.append(key)
            if each is not None:
                each(key, rec)
        live = current_pack(self)
        live_keys = pack_keys(live / "pack.json") if live else []
        finished = set(keys)
        lost = [k for k in live_keys if k not in finished]
        if lost:
            raise BadDataset(self.work / "episodes", f"episodes {lost} of the live dataset are no longer "
                             "finished; refusing to pack a dataset without them")
        return keys

    def writer(self, key: str, identity: str) -> EpisodeWriter:
        return EpisodeWriter(self, key, identity)

    def clean_tmp(self) -> None:
        shutil.rmtree(self.work / "tmp", ignore_errors=True)

    # ---- added videos (later stages) -----------------------------------------------------
    def add_video_feature(self, key: str) -> None:
        """Declare a new video feature (main process only)."""
        new = self.spec.with_video(key)
        if new != self.spec:
            self.spec = new
            self._write_description()

    def video_identity(self, episode_key: str, video_key: str) -> str | None:
        path = self.episode_dir(episode_key) / f"{video_key}.json"
        try:
            return json.loads(path.read_text())["identity"]
        except (OSError, json.JSONDecodeError, KeyError):
            return None

    def video_path(self, episode_key: str, video_key: str) -> Path:
        return self.episode_dir(episode_key) / f"{video_key}.mp4"

    def video_record(self, episode_key: str, video_key: str) -> dict[str, Any]:
        """The ``<video_key>.json`` of an added video ({} if absent)."""
        try:
            return json.loads((self.episode_dir(episode_key) / f"{video_key}.json").read_text())
        except (OSError, json.JSONDecodeError):
            return {}

    def add_video(self, episode_key: str, video_key: str, frames: Iterable[np.ndarray],
                  identity: str, width: int | None = None, height: int | None = None,
                  meta: dict[str, Any] | None = None) -> int:
        """Encode ``frames`` as ``video_key`` of a finished episode, atomically; returns the count.

        Frames must be (height, width, 3) uint8 RGB (default: the dataset's stored size). The
        count must equal the episode length. ``meta`` (json-able) is merged into the episode's
        metadata when packed (``meta/skelpipe.json``), e.g. ``{"overlay": {...}}``.
        """
        rec = self.record(episode_key)
        if rec is None:
            raise BadDataset(self.root, f"episode {episode_key!r} is not finished")
        width = width or self.spec.image_width
        height = height or self.spec.image_height
        final = self.video_path(episode_key, video_key)
        tmp = final.with_name(f".{final.name}.{uuid.uuid4().hex[:8]}.tmp.mp4")
        stats = ImageStats()
        try:
            with VideoWriter(tmp, width, height, self.spec.fps, self.spec.video) as vw:
                # the frames (decode + drawing) are made in a thread while this one encodes
                for frame in prefetch(frames, IMAGES_IN_FLIGHT, "frames"):
                    vw.write(frame)
                    stats.add(frame)
            if vw.count != rec["length"]:
                raise ValueError(f"{video_key}: {vw.count} frames for an episode of {rec['length']}")
            os.replace(tmp, final)
        finally:
            tmp.unlink(missing_ok=True)
        write_json(final.with_suffix(".json"), {"identity": identity, "width": width, "height": height,
                                                "frames": vw.count, "stats": stats.result(),
                                                "meta": meta or {}})
        return vw.count

    def pack(self, progress: Progress | None = None, episodes_file_mb: float = EPISODES_FILES_SIZE_IN_MB) -> bool:
        """Assemble the LeRobot v3 layout from finished episodes (see :mod:`.pack`); ``progress``
        is called as ``progress(phase, episodes done, total)``."""
        return pack(self, progress, episodes_file_mb)

    def lock(self, shared: bool = False) -> DatasetLock:
        """Exclusive (pack, normal stage runs) or shared (sharded stage runs) dataset lock."""
        return DatasetLock(self.work / "lock", shared, self.worker_lock_path)

    @property
    def worker_lock_path(self) -> Path:
        """The file every pool worker writing this dataset holds a shared flock on."""
        return self.work / "workers.lock"


#: Seconds an exclusive dataset lock waits for the pool workers of a killed run to exit.
ORPHAN_WAIT_S = 10.0


class DatasetLock:
    """An advisory lock on the dataset (fcntl), held by the stage's main process.

    The exclusive lock also waits (up to :data:`ORPHAN_WAIT_S`) until no pool worker of an earlier
    run holds ``worker_lock`` (workers die with their parent, so this only bridges the moment
    between a kill and their exit), and otherwise fails: a new run never races with orphans.
    """

    def __init__(self, path: Path, shared: bool = False, worker_lock: Path | None = None):
        self.path = path
        self.shared = shared
        self.worker_lock = worker_lock
        self._fh = None

    def __enter__(self) -> DatasetLock:
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "a")
        try:
            fcntl.flock(self._fh, (fcntl.LOCK_SH if self.shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        except BlockingIOError:
            self._fh.close()
            raise BadDataset(self.path.parents[1], "another skelpipe process is writing this dataset") from None
        if not self.shared and self.worker_lock is not None:
            try:
                _wait_for_no_workers(self.worker_lock, self.path.parents[1])
            except BaseException:
                self.__exit__()
                raise
        return self

    def __exit__(self, *exc: Any) -> None:
        import fcntl

        fcntl.flock(self._fh, fcntl.LOCK_UN)
        self._fh.close()


def _wait_for_no_workers(path: Path, root: Path) -> None:
    import fcntl
    import time

    deadline = time.monotonic() + ORPHAN_WAIT_S
    with open(path, "a") as fh:
        while True:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.flock(fh, fcntl.LOCK_UN)
                return
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise BadDataset(root, "worker processes of an earlier skelpipe run are still writing "
                                           "this dataset; wait for them to exit (or kill them) and rerun") from None
                time.sleep(0.1)


class EpisodeWriter:
    """Writes one episode into ``tmp/`` frame by frame; :meth:`commit` renames it into place.

    Memory is flat in episode length: vectors are flushed to parquet every ``FRAME_BATCH`` frames
    and frames are encoded as they arrive, by an encoder thread (PyAV releases the GIL while x264
    works, so the encode overlaps the caller's decoding on a second core) with at most
    ``IMAGES_IN_FLIGHT`` frames queued. The writer keeps a reference to each image until it is
    encoded: callers hand over a fresh array per frame and do not modify it afterwards.
    """

    def __init__(self, ds: Dataset, key: str, identity: str):
        if not key or "/" in key or key.startswith("."):
            raise ValueError(f"bad episode key {key!r}")
        self.ds, self.key, self.identity = ds, key, identity
        self.spec = ds.spec
        self.tmp = ds.work / "tmp" / f"{key}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        self.tmp.mkdir(parents=True)
        self.task = ""
        self.meta: dict[str, Any] = {}
        self.length = 0
        self.images = 0
        self._features = self.spec.vector_features
        self._schema = vector_schema(self._features)
        self._pq = frames_writer(self.tmp / "frames.parquet", self._schema)
        self._buffer: dict[str, list[np.ndarray]] = {f.key: [] for f in self._features}
        self._vstats = {f.key: VectorStats(f.shape[0], validity_gate() if f.key == KEYPOINTS_FEATURE else None)
                        for f in self._features}
        self._istats = ImageStats()
        self._kp_points: list[np.ndarray] = []
        self._kp_stats: list[KeypointStats] = []
        self._video = VideoWriter(self.tmp / f"{RGB_FEATURE}.mp4", self.spec.image_width,
                                  self.spec.image_height, self.spec.fps, self.spec.video)
        self._encoder: Sink | None = None       # started by the first image
        self.images_in_flight = IMAGES_IN_FLIGHT
        self._stats_in_caller = False  # image statistics in the encoder thread (see expect_bursts)
        self.on_frame = None  # optional progress callback

    def set_task(self, task: str) -> None:
        self.task = str(task)

    def add_frame(self, values: dict[str, np.ndarray]) -> None:
        """One frame: the RGB image (H, W, 3) uint8 and every vector feature of the spec."""
        rgb = values.get(RGB_FEATURE)
        if rgb is None:
            raise ValueError(f"frame lacks {RGB_FEATURE}")
        self.add_image(rgb)
        self.add_vectors(values)

    def expect_bursts(self, frames: int) -> None:
        """Let up to ``frames`` images (at most ``BURST_BUFFER_BYTES``) wait for the encoder, for a
        caller that hands frames over in bursts (ingest-robot emits a synchronised chunk at a time):
        with a short queue the caller and the encoder would take turns instead of overlapping.
        Such a caller waits for room between bursts, so the image statistics move to its thread:
        the encoder thread, the critical path, then only encodes (same statistics: the histogram
        counts are order-free integers). Call before the first image."""
        frame_bytes = self.spec.image_width * self.spec.image_height * 3
        self.images_in_flight = max(IMAGES_IN_FLIGHT, min(frames, BURST_BUFFER_BYTES // max(1, frame_bytes)))
        self._stats_in_caller = True

    def add_image(self, rgb: np.ndarray) -> None:
        """The next frame's RGB image (H, W, 3) uint8 alone. With :meth:`add_vectors` for the same
        frames (in any interleaving, e.g. images from an encoder thread during a first pass and
        vectors after a whole-clip fit), the episode is the same as with :meth:`add_frame`."""
        if self._encoder is None:
            self._encoder = Sink(self._encode, self.images_in_flight, "encode")
        if self._stats_in_caller:
            self._istats.add(rgb)
        self._encoder.put(rgb)
        self.images += 1

    def _encode(self, rgb: np.ndarray) -> None:
        """Encoder thread: one image into the video (and the image statistics, unless the caller
        takes them: :meth:`expect_bursts`)."""
        self._video.write(rgb)
        if not self._stats_in_caller:
            self._istats.add(rgb)

    def add_vectors(self, values: dict[str, np.ndarray]) -> None:
        """The next frame's vector features (every one of the spec); extra keys are ignored."""
        for f in self._features:
            if f.key not in values:
                raise ValueError(f"frame lacks feature {f.key!r}")
            x = np.asarray(values[f.key], dtype=np.dtype(f.dtype)).reshape(-1)
            if x.shape != f.shape:
                raise ValueError(f"feature {f.key!r}: shape {x.shape}, expected {f.shape}")
            self._buffer[f.key].append(x)
        kp = from_flat(self._buffer[KEYPOINTS_FEATURE][-1])
        self._kp_points.append(valid_points(kp))
        self.length += 1
        if len(self._buffer[KEYPOINTS_FEATURE]) >= FRAME_BATCH:
            self._flush()
        if self.on_frame is not None:
            self.on_frame()

    def _flush(self) -> None:
        if not self._buffer[KEYPOINTS_FEATURE]:
            return
        arrays = []
        for f in self._features:
            self._vstats[f.key].add_many(np.stack(self._buffer[f.key]))   # statistics a batch at a time
            flat = pa.array(np.concatenate(self._buffer[f.key]), _PA_TYPES[f.dtype])
            arrays.append(flat if f.shape == (1,) else pa.FixedSizeListArray.from_arrays(flat, f.shape[0]))
            self._buffer[f.key] = []
        self._pq.write_table(pa.Table.from_arrays(arrays, schema=self._schema))
        if self._kp_points:
            self._kp_stats.append(KeypointStats.from_points(np.concatenate(self._kp_points)))
            self._kp_points = []

    def commit(self) -> dict[str, Any]:
        """Finish files, write ``episode.json`` and rename the episode into place atomically."""
        if self.length == 0:
            self.abort()
            raise BadInput(self.meta.get("source"), "no usable frames: the episode would be empty")
        if self.images != self.length:
            self.abort()
            raise ValueError(f"episode {self.key}: {self.images} images but {self.length} vector rows")
        try:
            if self._encoder is not None:
                self._encoder.close()              # the last queued images; re-raises an encode error
        except BaseException:
            self.abort()
            raise
        self._flush()
        self._pq.close()
        self._video.close()
        record = {
            "key": self.key, "identity": self.identity, "task": self.task, "length": self.length,
            "skelpipe_version": __version__, "meta": self.meta,
            "stats": {k: s.result() for k, s in self._vstats.items()} | {RGB_FEATURE: self._istats.result()},
            "keypoint_stats": KeypointStats.combine(self._kp_stats).to_json(),
        }
        write_json(self.tmp / "episode.json", record)
        final = self.ds.episode_dir(self.key)
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.exists():
            trash = self.ds.work / "tmp" / f"old-{self.key}-{uuid.uuid4().hex[:8]}"
            os.replace(final, trash)
            os.replace(self.tmp, final)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(self.tmp, final)
        return record

    def abort(self) -> None:
        if self._encoder is not None:
            self._encoder.cancel()
        try:
            self._pq.close()
        except Exception:  # best effort: aborting must not hide the error that caused it
            pass
        try:
            self._video.__exit__(RuntimeError, None, None)
        except Exception:  # best effort: aborting must not hide the error that caused it
            pass
        shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


@contextmanager
def stage_dataset(root: str | Path, spec: DatasetSpec, shared: bool = False) -> Iterator[Dataset]:
    """Open (or create) the output dataset of a stage and hold its lock (``shared`` for --shard runs).

    If the stage fails with a user error and the dataset did not exist before, the folder is
    removed again (no partial dataset is left behind); an existing dataset keeps its live pack
    and its finished episodes (a rerun resumes).
    """
    root = Path(root)
    existed = Dataset.is_dataset(root)
    was_empty_dir = root.is_dir() and not any(root.iterdir())
    ds = Dataset.create_or_open(root, spec)
    try:
        with ds.lock(shared):
            yield ds
    except (SkelpipeError, OSError):
        if not existed:
            shutil.rmtree(root, ignore_errors=True)
            if was_empty_dir:
                root.mkdir()
        raise
