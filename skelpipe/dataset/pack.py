"""Pack: assemble the LeRobot v3.0 layout from the finished episodes of the work area.

The new layout is built completely in ``.skelpipe/packs/<n>/`` and then made live by atomically
replacing the symlink ``.skelpipe/current``. ``DATASET/meta``, ``DATASET/data`` and
``DATASET/videos`` are fixed relative symlinks through ``current``, so a reader (or a crash at
any moment) sees either the previous dataset or the new one, never a mix. Packing re-muxes
videos (never re-encodes) and computes every timestamp from integer frame counts.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .. import __version__
from ..errors import BadDataset
from ..hashing import canonical_json
from ..keypoints import KEYPOINTS_FEATURE, validity_gate
from ..video import concat_remux
from .card import CARD_NAME, dataset_card
from .files import read_episode_frames, write_json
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
from .stats import KeypointStats, VectorStats, aggregate, array_stats

if TYPE_CHECKING:
    from .work import Dataset

LIVE_DIRS = ("meta", "data", "videos")
MB = 1 << 20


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


def _assign_files(sizes: list[int], limit_mb: int) -> list[tuple[int, int]]:
    """(chunk, file) per episode: a file rolls over before it would pass ``limit_mb``."""
    out, chunk, file, used = [], 0, 0, 0
    for size in sizes:
        if used > 0 and used + size > limit_mb * MB:
            file += 1
            used = 0
            if file >= CHUNKS_SIZE:
                chunk, file = chunk + 1, 0
        out.append((chunk, file))
        used += size
    return out


def pack_manifest(ds: Dataset, keys: list[str]) -> dict[str, Any]:
    """What a pack is made of: episode and video identities, in order (to skip repeat packs)."""
    return {"skelpipe_version": __version__, "spec": ds.spec.to_json(),
            "episodes": [[k, ds.record(k)["identity"],
                          {v: ds.video_identity(k, v) for v in ds.spec.video_keys if v != RGB_FEATURE}]
                         for k in keys]}


def current_pack(ds: Dataset) -> Path | None:
    link = ds.work / "current"
    return (ds.work / os.readlink(link)) if link.is_symlink() else None


def pack(ds: Dataset, progress: Callable[[str], None] | None = None) -> bool:
    """Pack the finished episodes. Returns False when the live pack is already up to date.
    An episode that cannot be read is a BadDataset; the live dataset then stays as it was."""
    keys = ds.packable_keys()
    manifest = pack_manifest(ds, keys)
    live = current_pack(ds)
    if live is not None and (live / "pack.json").is_file():
        if json.loads((live / "pack.json").read_text()) == json.loads(canonical_json(manifest)):
            _ensure_live_links(ds)
            return False
    packs = ds.work / "packs"
    packs.mkdir(exist_ok=True)
    number = 1 + max([int(p.name) for p in packs.iterdir() if p.name.isdigit()], default=0)
    build = packs / f"{number:06d}.building"
    shutil.rmtree(build, ignore_errors=True)
    build.mkdir()
    try:
        _build(ds, keys, build, progress)
        write_json(build / "pack.json", json.loads(canonical_json(manifest)))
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


def _build(ds: Dataset, keys: list[str], out: Path, progress: Callable[[str], None] | None) -> None:
    spec, fps = ds.spec, ds.spec.fps
    records = [ds.record(k) for k in keys]
    n_eps = len(records)
    lengths = [int(r["length"]) for r in records]
    video_keys = [v for v in spec.video_keys if _complete_video(ds, keys, v)] if keys else [RGB_FEATURE]
    tasks: list[str] = []
    for r in records:
        if r["task"] not in tasks:
            tasks.append(r["task"])
    task_index = {t: i for i, t in enumerate(tasks)}

    # ---- data parquet: one row group per episode -----------------------------------------
    data_files = _assign_files([(ds.episode_dir(k) / "frames.parquet").stat().st_size for k in keys],
                               DATA_FILES_SIZE_IN_MB)
    writers: dict[tuple[int, int], pq.ParquetWriter] = {}
    starts = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    default_stats: list[dict[str, dict]] = []
    pooled_keypoints = VectorStats(len(validity_gate()), validity_gate())  # valid-only, over every frame
    for ep, (key, rec) in enumerate(zip(keys, records)):
        if progress:
            progress(f"data {ep + 1}/{n_eps}")
        table = read_episode_frames(ds, key)
        T = lengths[ep]
        if table.num_rows != T:
            raise BadDataset(ds.episode_dir(key), f"frames.parquet has {table.num_rows} rows, episode.json says {T}")
        frame_index = np.arange(T, dtype=np.int64)
        defaults = {
            "timestamp": (frame_index / fps).astype(np.float32),
            "frame_index": frame_index,
            "episode_index": np.full(T, ep, dtype=np.int64),
            "index": starts[ep] + frame_index,
            "task_index": np.full(T, task_index[rec["task"]], dtype=np.int64),
        }
        for name, col in defaults.items():
            table = table.append_column(name, pa.array(col))
        default_stats.append({name: array_stats(col) for name, col in defaults.items()})
        pooled_keypoints.add_many(np.asarray(table.column(KEYPOINTS_FEATURE).combine_chunks().flatten()).reshape(T, -1))
        chunk, file = data_files[ep]
        if (chunk, file) not in writers:
            for w in writers.values():
                w.close()
            writers.clear()
            path = out / data_path(chunk, file)
            path.parent.mkdir(parents=True, exist_ok=True)
            writers[(chunk, file)] = pq.ParquetWriter(path, table.schema)
        writers[(chunk, file)].write_table(table, row_group_size=max(T, 1))
    for w in writers.values():
        w.close()

    # ---- videos: concatenated by remux, per key, rolling over independently ---------------
    video_cols: dict[str, dict[str, list]] = {}
    for vkey in video_keys:
        paths = [ds.video_path(k, vkey) for k in keys]
        assign = _assign_files([p.stat().st_size for p in paths], VIDEO_FILES_SIZE_IN_MB)
        cols = {"chunk_index": [], "file_index": [], "from_timestamp": [], "to_timestamp": []}
        groups: dict[tuple[int, int], list[int]] = {}
        for ep, cf in enumerate(assign):
            groups.setdefault(cf, []).append(ep)
        for (chunk, file), eps in groups.items():
            if progress:
                progress(f"video {vkey} file {file}")
            target = out / video_path(vkey, chunk, file)
            target.parent.mkdir(parents=True, exist_ok=True)
            counts = concat_remux([paths[e] for e in eps], target)
            before = 0
            for e, count in zip(eps, counts):
                if count != lengths[e]:
                    raise BadDataset(paths[e], f"video has {count} frames, episode has {lengths[e]}")
                cols["chunk_index"].append(chunk)
                cols["file_index"].append(file)
                cols["from_timestamp"].append(before / fps)
                cols["to_timestamp"].append((before + count) / fps)
                before += count
        video_cols[vkey] = cols

    # ---- per-episode stats ----------------------------------------------------------------
    ep_stats: list[dict[str, dict]] = []
    for ep, (key, rec) in enumerate(zip(keys, records)):
        s = {k: v for k, v in rec["stats"].items() if k != RGB_FEATURE or RGB_FEATURE in video_keys}
        for vkey in video_keys:
            if vkey != RGB_FEATURE:
                s[vkey] = ds.video_record(key, vkey)["stats"]
        s.update(default_stats[ep])
        ep_stats.append(s)
    feature_names = [f.key for f in spec.vector_features] + list(video_keys) + list(DEFAULT_FEATURES)

    # ---- meta/episodes ----------------------------------------------------------------------
    columns: dict[str, Any] = {
        "episode_index": pa.array(np.arange(n_eps, dtype=np.int64)),
        "tasks": pa.array([[r["task"]] for r in records], pa.list_(pa.string())),
        "length": pa.array(lengths, pa.int64()),
        "data/chunk_index": pa.array([c for c, _ in data_files], pa.int64()),
        "data/file_index": pa.array([f for _, f in data_files], pa.int64()),
        "dataset_from_index": pa.array(starts[:-1], pa.int64()),
        "dataset_to_index": pa.array(starts[1:], pa.int64()),
    }
    for vkey, cols in video_cols.items():
        columns[f"videos/{vkey}/chunk_index"] = pa.array(cols["chunk_index"], pa.int64())
        columns[f"videos/{vkey}/file_index"] = pa.array(cols["file_index"], pa.int64())
        columns[f"videos/{vkey}/from_timestamp"] = pa.array(cols["from_timestamp"], pa.float64())
        columns[f"videos/{vkey}/to_timestamp"] = pa.array(cols["to_timestamp"], pa.float64())
    columns["meta/episodes/chunk_index"] = pa.array(np.zeros(n_eps, dtype=np.int64))
    columns["meta/episodes/file_index"] = pa.array(np.zeros(n_eps, dtype=np.int64))
    for name in feature_names:
        for stat in (ep_stats[0][name] if n_eps else {}):
            columns[f"stats/{name}/{stat}"] = pa.array([s[name][stat] for s in ep_stats])
    ep_path = out / episodes_path(0, 0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(columns), ep_path)

    # ---- tasks, stats, info, skelpipe metadata ---------------------------------------------------
    tasks_table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                            "task": pa.array(tasks, pa.string())})
    tasks_table = tasks_table.replace_schema_metadata(
        pandas_index_metadata("task", [("task_index", "int64"), ("task", "unicode")]))
    pq.write_table(tasks_table, out / "meta" / "tasks.parquet")

    global_stats = {name: aggregate([s[name] for s in ep_stats]) for name in feature_names} if n_eps else {}
    if n_eps:
        global_stats[KEYPOINTS_FEATURE] = pooled_keypoints.result()
    write_json(out / "meta" / "stats.json", global_stats)

    video_sizes = {}
    for vkey in video_keys:
        if vkey == RGB_FEATURE or not keys:
            video_sizes[vkey] = (spec.image_width, spec.image_height)
        else:
            vj = ds.video_record(keys[0], vkey)
            video_sizes[vkey] = (vj["width"], vj["height"])
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": spec.robot_type,
        "total_episodes": n_eps,
        "total_frames": int(starts[-1]),
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": int(fps),
        "splits": {"train": f"0:{n_eps}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": info_features(spec, video_sizes),
    }
    write_json(out / "meta" / "info.json", info)
    (out / CARD_NAME).write_text(dataset_card(info, spec.kind))
    write_json(out / "meta" / "skelpipe.json", {
        "skelpipe_version": __version__,
        "kind": spec.kind,
        "spec": spec.to_json(),
        "keypoint_stats": KeypointStats.combine(
            [KeypointStats.from_json(r["keypoint_stats"]) for r in records]).to_json(),
        "episodes": [{"episode_index": i, "key": k, "identity": r["identity"], "task": r["task"],
                      "length": r["length"], "meta": _episode_meta(ds, k, r, video_keys),
                      "videos": {v: ds.video_identity(k, v) for v in video_keys if v != RGB_FEATURE}}
                     for i, (k, r) in enumerate(zip(keys, records))],
    })
    if not keys:  # an empty dataset still has the folders readers expect
        (out / "data").mkdir(exist_ok=True)
        (out / "videos").mkdir(exist_ok=True)


def _complete_video(ds: Dataset, keys: list[str], vkey: str) -> bool:
    """A video feature is packed only when every episode has it, all at one frame size."""
    if vkey == RGB_FEATURE:
        return True
    sizes = {(r.get("width"), r.get("height")) for r in (ds.video_record(k, vkey) for k in keys)}
    if all(ds.video_path(k, vkey).is_file() for k in keys) and len(sizes) == 1:
        return True
    from ..progress import warn

    warn(f"{ds.root}: {vkey} is missing or differs in size for some episodes and is left out of the "
         "pack; run the stage that makes it again (e.g. skelpipe render-overlay)")
    return False


def _episode_meta(ds: Dataset, key: str, record: dict[str, Any], video_keys: list[str]) -> dict[str, Any]:
    """The episode's metadata plus that of the videos later stages added to it."""
    meta = dict(record["meta"])
    for vkey in video_keys:
        if vkey != RGB_FEATURE:
            meta.update(ds.video_record(key, vkey).get("meta", {}))
    return meta
