"""``skelpipe validate``: check every LeRobot v3.0 rule (and skelpipe's own) on a packed dataset.

Each violated rule is one line of the returned list; an empty list means valid. The rules are
those ``LeRobotDataset(repo_id, root=DIR)`` relies on, plus the pitfalls that break consumers
(float-drifting timestamps, B-frames, multi-dimensional features, tasks without a pandas index).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import av
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from ..keypoints import FLAT_SIZE, KEYPOINTS_FEATURE, flat_names
from .schema import CODEBASE_VERSION, DATA_PATH, DEFAULT_FEATURES, VIDEO_PATH

REQUIRED_INFO = ("codebase_version", "fps", "features", "total_episodes", "total_frames", "total_tasks",
                 "chunks_size", "data_path", "video_path")
REQUIRED_EPISODE_COLUMNS = ("episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                            "dataset_from_index", "dataset_to_index")
VIDEO_COLUMNS = ("chunk_index", "file_index", "from_timestamp", "to_timestamp")
TOLERANCE_S = 1e-4


def validate(root: str | Path) -> list[str]:
    """All rule violations of the dataset at ``root`` (empty = valid)."""
    root = Path(root)
    errors: list[str] = []
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        return [f"{info_path}: missing"]
    try:
        info = json.loads(info_path.read_text())
    except json.JSONDecodeError as exc:
        return [f"{info_path}: not JSON ({exc})"]
    if not isinstance(info, dict) or not isinstance(info.get("features"), dict):
        return [f"{info_path}: not a LeRobot info object (no features)"]
    errors += _check_info(info)
    if any(k not in info for k in REQUIRED_INFO) or not isinstance(info["fps"], int) or info["fps"] <= 0:
        return errors  # the other checks need these; every other class of violation is reported together
    features = info["features"]
    video_keys = [k for k, f in features.items() if f.get("dtype") == "video"]

    tasks = _check_tasks(root, errors)
    episodes = _read_episodes(root, errors)
    if episodes is None:
        return errors + _check_files_readable(root) + _check_stats_file(root)
    if len(episodes) != info["total_episodes"]:
        errors.append(f"total_episodes is {info['total_episodes']} but meta/episodes has {len(episodes)} rows")
    if [e["episode_index"] for e in episodes] != list(range(len(episodes))):
        errors.append("meta/episodes: episode_index must be 0..N-1 in order")
    missing = [col for col in REQUIRED_EPISODE_COLUMNS + tuple(f"videos/{k}/{c}" for k in video_keys for c in VIDEO_COLUMNS)
               if episodes and col not in episodes[0]]
    if missing:
        return (errors + [f"meta/episodes: missing column {col!r}" for col in missing]
                + _check_files_readable(root) + _check_stats_file(root))
    expected_from = 0
    for e in episodes:
        if e["dataset_from_index"] != expected_from or e["dataset_to_index"] - e["dataset_from_index"] != e["length"]:
            errors.append(f"episode {e['episode_index']}: dataset_from/to_index {e['dataset_from_index']}.."
                          f"{e['dataset_to_index']} inconsistent with length {e['length']} (expected start {expected_from})")
        expected_from = e["dataset_to_index"]
        for t in e["tasks"] or []:
            if tasks is not None and t not in tasks:
                errors.append(f"episode {e['episode_index']}: task {t!r} not in meta/tasks.parquet")
    if expected_from != info["total_frames"]:
        errors.append(f"total_frames is {info['total_frames']} but episodes cover {expected_from}")
    if tasks is not None and len(tasks) != info["total_tasks"]:
        errors.append(f"total_tasks is {info['total_tasks']} but meta/tasks.parquet has {len(tasks)}")

    errors += _check_data(root, info, episodes, tasks)
    for key in video_keys:
        errors += _check_videos(root, info, episodes, key)
    return errors + _check_stats_file(root)


def _unreadable(path: Path, root: Path, exc: BaseException) -> str:
    text = " ".join(str(exc).split())[:120] or exc.__class__.__name__
    return f"{path.relative_to(root)}: unreadable or corrupt ({exc.__class__.__name__}: {text})"


def _check_stats_file(root: Path) -> list[str]:
    path = root / "meta" / "stats.json"
    if not path.is_file():
        return ["meta/stats.json: missing (training normalisers need it)"]
    try:
        json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        return [_unreadable(path, root, exc)]
    return []


def _check_files_readable(root: Path) -> list[str]:
    """Without usable meta/episodes: at least say which data files are corrupt."""
    errors = []
    for path in sorted((root / "data").glob("chunk-*/file-*.parquet")):
        try:
            pq.ParquetFile(path).read()
        except (OSError, pa.ArrowException) as exc:
            errors.append(_unreadable(path, root, exc))
    return errors


def _check_info(info: dict[str, Any]) -> list[str]:
    errors = [f"meta/info.json: missing {k!r}" for k in REQUIRED_INFO if k not in info]
    if errors:
        return errors
    if info["codebase_version"] != CODEBASE_VERSION:
        errors.append(f"meta/info.json: codebase_version {info['codebase_version']!r}, expected {CODEBASE_VERSION!r}")
    if not isinstance(info["fps"], int) or info["fps"] <= 0:
        errors.append(f"meta/info.json: fps must be a positive integer, got {info['fps']!r}")
    if info["data_path"] != DATA_PATH:
        errors.append(f"meta/info.json: data_path {info['data_path']!r}, expected {DATA_PATH!r}")
    if info["video_path"] not in (VIDEO_PATH, None):
        errors.append(f"meta/info.json: video_path {info['video_path']!r}, expected {VIDEO_PATH!r}")
    feats = info["features"]
    for name, spec in DEFAULT_FEATURES.items():
        f = feats.get(name)
        if f is None:
            errors.append(f"meta/info.json: default feature {name!r} missing")
        elif f.get("dtype") != spec["dtype"] or list(f.get("shape", [])) != [1]:
            errors.append(f"meta/info.json: feature {name!r} must be {spec['dtype']} shape [1]")
    for name, f in feats.items():
        if "/" in name:
            errors.append(f"meta/info.json: feature name {name!r} contains '/'")
        if not {"dtype", "shape"} <= set(f):
            errors.append(f"meta/info.json: feature {name!r} lacks dtype/shape")
            continue
        if f["dtype"] == "video":
            if len(f["shape"]) != 3 or f.get("names") != ["height", "width", "channels"]:
                errors.append(f"meta/info.json: video feature {name!r} needs shape [H, W, 3] and names height/width/channels")
        elif len(f["shape"]) != 1:
            errors.append(f"meta/info.json: feature {name!r} has shape {f['shape']}; keep non-video features 1-D")
        elif f.get("names") is not None and len(f["names"]) != f["shape"][0]:
            errors.append(f"meta/info.json: feature {name!r} has {len(f['names'])} names for shape {f['shape']}")
    kp = feats.get(KEYPOINTS_FEATURE)
    if kp is not None and (kp.get("shape") != [FLAT_SIZE] or kp.get("names") != flat_names()):
        errors.append(f"meta/info.json: {KEYPOINTS_FEATURE} must be float32 [{FLAT_SIZE}] with skelpipe's names")
    return errors


def _check_tasks(root: Path, errors: list[str]) -> list[str] | None:
    path = root / "meta" / "tasks.parquet"
    if not path.is_file():
        errors.append("meta/tasks.parquet: missing (lerobot then silently reaches for the hub)")
        return None
    try:
        t = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        errors.append(_unreadable(path, root, exc))
        return None
    meta = (t.schema.metadata or {}).get(b"pandas")
    if meta is None or json.loads(meta).get("index_columns") != ["task"]:
        errors.append("meta/tasks.parquet: 'task' must be the pandas index (else lerobot returns task 0)")
    if "task" not in t.column_names or "task_index" not in t.column_names:
        errors.append("meta/tasks.parquet: needs columns task and task_index")
        return None
    idx = t.column("task_index").to_pylist()
    if sorted(idx) != list(range(len(idx))):
        errors.append("meta/tasks.parquet: task_index must be 0..N-1")
    order = np.argsort(idx)
    return [t.column("task")[int(i)].as_py() for i in order]


def _read_episodes(root: Path, errors: list[str]) -> list[dict[str, Any]] | None:
    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        errors.append("meta/episodes/chunk-000/file-000.parquet: missing")
        return None
    rows: list[dict[str, Any]] = []
    for f in files:
        try:
            cols = pq.read_schema(f).names
            keep = [c for c in cols if not c.startswith("stats/")]
            these = pq.read_table(f, columns=keep).to_pylist()
        except (OSError, pa.ArrowException) as exc:
            errors.append(_unreadable(f, root, exc))
            return None
        errors += _check_episodes_file(root, f, these)
        rows.extend(these)
    if rows and "episode_index" not in rows[0]:
        errors.append("meta/episodes: missing column 'episode_index'")
        return None
    if [r["episode_index"] for r in rows] != sorted(r["episode_index"] for r in rows):
        errors.append("meta/episodes: the files, read in path order, must hold the episodes in episode_index "
                      "order (lerobot concatenates them and takes row i for episode i)")
    return sorted(rows, key=lambda r: r["episode_index"])


def _check_episodes_file(root: Path, path: Path, rows: list[dict[str, Any]]) -> list[str]:
    """The rows of a meta/episodes file name that file in ``meta/episodes/chunk_index|file_index``
    (lerobot's writer finds the file to append to from the last row)."""
    try:
        where = (int(path.parent.name.split("-", 1)[1]), int(path.stem.split("-", 1)[1]))
    except (IndexError, ValueError):
        return []
    bad = [r.get("episode_index") for r in rows if "meta/episodes/chunk_index" in r
           and (r["meta/episodes/chunk_index"], r.get("meta/episodes/file_index")) != where]
    if not bad:
        return []
    return [f"{path.relative_to(root)}: episodes {bad[:5]}{' ...' if len(bad) > 5 else ''} give another file in "
            f"meta/episodes/chunk_index, meta/episodes/file_index (expected {where[0]}, {where[1]})"]


def _check_data(root: Path, info: dict[str, Any], episodes: list[dict], tasks: list[str] | None) -> list[str]:
    errors: list[str] = []
    fps = info["fps"]
    features = info["features"]
    columns = [k for k, f in features.items() if f.get("dtype") != "video"]
    by_file: dict[tuple[int, int], list[dict]] = {}
    for e in episodes:
        by_file.setdefault((e["data/chunk_index"], e["data/file_index"]), []).append(e)
    for (chunk, file), eps in sorted(by_file.items()):
        path = root / DATA_PATH.format(chunk_index=chunk, file_index=file)
        if not path.is_file():
            errors.append(f"{path.relative_to(root)}: missing")
            continue
        try:
            pf = pq.ParquetFile(path)
        except (OSError, pa.ArrowException) as exc:
            errors.append(_unreadable(path, root, exc))
            continue
        names = pf.schema_arrow.names
        missing = [c for c in columns if c not in names]
        if missing:
            errors.append(f"{path.relative_to(root)}: missing columns {missing}")
            continue
        if names[: len(columns)] != columns:
            errors.append(f"{path.relative_to(root)}: columns not in features order")
        for name in columns:
            f = features[name]
            typ = pf.schema_arrow.field(name).type
            if not isinstance(f.get("shape"), list) or not f["shape"]:
                continue  # reported by the info checks
            if f["shape"] != [1]:
                if not (pa.types.is_fixed_size_list(typ) and typ.list_size == f["shape"][0]):
                    errors.append(f"{path.relative_to(root)}: column {name} must be fixed_size_list[{f['shape'][0]}], is {typ}")
            elif str(typ) not in (f["dtype"], {"float32": "float", "float64": "double"}.get(f["dtype"], "")):
                errors.append(f"{path.relative_to(root)}: column {name} has type {typ}, expected {f['dtype']}")
        if pf.metadata.num_row_groups != len(eps):
            errors.append(f"{path.relative_to(root)}: {pf.metadata.num_row_groups} row groups for {len(eps)} episodes "
                          "(write one row group per episode)")
        try:
            table = pf.read(columns=["timestamp", "frame_index", "episode_index", "index", "task_index"]
                            + ([KEYPOINTS_FEATURE] if KEYPOINTS_FEATURE in names else []))
        except (OSError, pa.ArrowException) as exc:
            errors.append(_unreadable(path, root, exc))
            continue
        ep_col = table.column("episode_index").to_numpy()
        for e in eps:
            sel = np.nonzero(ep_col == e["episode_index"])[0]
            i = e["episode_index"]
            if len(sel) != e["length"]:
                errors.append(f"episode {i}: {len(sel)} rows in {path.relative_to(root)}, length says {e['length']}")
                continue
            if len(sel) and (sel[-1] - sel[0] + 1 != len(sel)):
                errors.append(f"episode {i}: rows are not contiguous")
            fi = table.column("frame_index").to_numpy()[sel]
            if not np.array_equal(fi, np.arange(len(sel))):
                errors.append(f"episode {i}: frame_index must restart at 0 and count up by 1")
            ts = table.column("timestamp").to_numpy()[sel]
            if not np.array_equal(ts, (np.arange(len(sel)) / fps).astype(np.float32)):
                errors.append(f"episode {i}: timestamp must equal frame_index / fps (computed from integers)")
            gi = table.column("index").to_numpy()[sel]
            if not np.array_equal(gi, np.arange(e["dataset_from_index"], e["dataset_to_index"])):
                errors.append(f"episode {i}: index must run dataset_from_index..dataset_to_index")
            ti = table.column("task_index").to_numpy()[sel]
            if tasks is not None and (ti.min(initial=0) < 0 or ti.max(initial=0) >= len(tasks)):
                errors.append(f"episode {i}: task_index out of range")
            if KEYPOINTS_FEATURE in names:
                kp = pc.list_flatten(table.column(KEYPOINTS_FEATURE)).to_numpy().reshape(-1, FLAT_SIZE)[sel]
                errors += _check_keypoints(kp, i)
    return errors


def _check_keypoints(flat: np.ndarray, ep: int) -> list[str]:
    kp = flat.reshape(-1, 2, 21, 4)
    errors = []
    valid = kp[..., 3]
    if not np.isin(valid, (0.0, 1.0)).all():
        errors.append(f"episode {ep}: keypoint valid flags must be 0 or 1")
    if not np.isfinite(kp).all():
        errors.append(f"episode {ep}: keypoints contain NaN or inf")
    if ((valid == 1) & ~(kp[..., 2] > 0)).any():
        errors.append(f"episode {ep}: a valid keypoint has depth <= 0")
    if (kp[valid == 0][:, :3] != 0).any():
        errors.append(f"episode {ep}: invalid keypoints must be stored as zeros")
    return errors


def _check_videos(root: Path, info: dict[str, Any], episodes: list[dict], key: str) -> list[str]:
    errors: list[str] = []
    fps = info["fps"]
    by_file: dict[tuple[int, int], list[dict]] = {}
    for e in episodes:
        by_file.setdefault((e[f"videos/{key}/chunk_index"], e[f"videos/{key}/file_index"]), []).append(e)
    params = set()
    for (chunk, file), eps in sorted(by_file.items()):
        path = root / VIDEO_PATH.format(video_key=key, chunk_index=chunk, file_index=file)
        rel = path.relative_to(root)
        if not path.is_file():
            errors.append(f"{rel}: missing")
            continue
        try:
            with av.open(str(path)) as c:
                s = c.streams.video[0]
                cc = s.codec_context
                params.add((cc.name, cc.width, cc.height, cc.pix_fmt, float(s.average_rate or 0)))
                if cc.has_b_frames:
                    errors.append(f"{rel}: has B-frames (Rerun's viewer stalls on them)")
                pts, keyframes = [], []
                for p in c.demux(s):
                    if p.pts is None:
                        continue
                    pts.append(p.pts)
                    keyframes.append(p.is_keyframe)
                tb = float(s.time_base)
        except (av.error.FFmpegError, IndexError) as exc:
            errors.append(f"{rel}: unreadable video ({exc.__class__.__name__})")
            continue
        order = np.argsort(pts)
        times = np.asarray(pts, dtype=np.float64)[order] * tb
        keyframes = np.asarray(keyframes)[order]
        expected = np.arange(len(times)) / fps
        if len(times) != sum(e["length"] for e in eps):
            errors.append(f"{rel}: {len(times)} frames, episodes need {sum(e['length'] for e in eps)}")
            continue
        if np.abs(times - expected).max(initial=0) > TOLERANCE_S:
            errors.append(f"{rel}: frame i is not at PTS i / fps")
        before = 0
        for e in sorted(eps, key=lambda e: e["episode_index"]):
            i = e["episode_index"]
            f0, t0 = e[f"videos/{key}/from_timestamp"], e[f"videos/{key}/to_timestamp"]
            if f0 != before / fps or t0 != (before + e["length"]) / fps:
                errors.append(f"episode {i}: videos/{key} from/to_timestamp {f0}/{t0}, expected "
                              f"{before / fps}/{(before + e['length']) / fps} (count of earlier frames / fps)")
            if e["length"] and not keyframes[before]:
                errors.append(f"episode {i}: videos/{key} window does not start on a keyframe")
            before += e["length"]
    if len(params) > 1:
        errors.append(f"videos/{key}: files differ in codec/size/pix_fmt/fps {sorted(params)}")
    f = info["features"][key]
    for p in params:
        if [p[2], p[1], 3] != f["shape"]:
            errors.append(f"videos/{key}: frame size {p[1]}x{p[2]} differs from feature shape {f['shape']}")
        if p[3] != "yuv420p":
            errors.append(f"videos/{key}: pix_fmt {p[3]}, expected yuv420p")
    return errors
