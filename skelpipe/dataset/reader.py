"""Read a packed skelpipe / LeRobot v3 dataset: metadata, per-episode columns, video frames."""

from __future__ import annotations

import json
from collections.abc import Iterator
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq

from ..camera import Intrinsics
from ..errors import BadConfig, BadDataset
from ..keypoints import KEYPOINTS_FEATURE, from_flat
from ..video import iter_frames
from .schema import SCHEMA_VERSION, WORK_DIR


class DatasetReader:
    """Reads the live pack of ``root`` (works on any LeRobot v3 dataset for the v3 parts)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not self.root.exists():
            raise BadDataset(self.root, "dataset folder not found")
        desc = self.root / WORK_DIR / "dataset.json"
        if desc.is_file():
            version = json.loads(desc.read_text()).get("schema_version")
            if version != SCHEMA_VERSION:
                raise BadDataset(self.root, f"dataset schema version {version!r}; "
                                            f"this skelpipe reads version {SCHEMA_VERSION}")
        info = self.root / "meta" / "info.json"
        if not info.is_file():
            raise BadDataset(self.root, "has no meta/info.json (not packed, or not a dataset)")
        self.info: dict[str, Any] = json.loads(info.read_text())
        if self.info.get("codebase_version") != "v3.0":
            raise BadDataset(info, f"codebase_version {self.info.get('codebase_version')!r}, expected 'v3.0'")
        self.fps = int(self.info["fps"])

    @cached_property
    def skelpipe(self) -> dict[str, Any]:
        path = self.root / "meta" / "skelpipe.json"
        return json.loads(path.read_text()) if path.is_file() else {"episodes": []}

    @cached_property
    def episodes(self) -> list[dict[str, Any]]:
        """Rows of meta/episodes/*.parquet (all files), sorted by episode_index."""
        files = sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        rows: list[dict[str, Any]] = []
        for f in files:
            rows.extend(pq.read_table(f).to_pylist())
        return sorted(rows, key=lambda r: r["episode_index"])

    @property
    def num_episodes(self) -> int:
        return len(self.episodes)

    def episode_row(self, ep: int) -> dict[str, Any]:
        """The meta/episodes row of episode ``ep``; BadConfig naming the valid range otherwise."""
        n = self.num_episodes
        if not 0 <= int(ep) < n:
            raise BadConfig(self.root, f"episode {ep}: the dataset has {n} episode{'s' if n != 1 else ''}"
                                       + (f" (0..{n - 1})" if n else ""))
        return self.episodes[int(ep)]

    @property
    def video_keys(self) -> list[str]:
        return [k for k, f in self.info["features"].items() if f["dtype"] == "video"]

    def tasks(self) -> list[str]:
        t = pq.read_table(self.root / "meta" / "tasks.parquet")
        order = np.argsort(t.column("task_index").to_numpy())
        return [t.column("task")[int(i)].as_py() for i in order]

    def episode_meta(self, ep: int) -> dict[str, Any]:
        eps = self.skelpipe.get("episodes", [])
        return eps[ep]["meta"] if ep < len(eps) else {}

    def intrinsics(self, ep: int) -> Intrinsics | None:
        meta = self.episode_meta(ep)
        return Intrinsics.from_json(meta["intrinsics"]) if meta.get("intrinsics") else None

    def data_file(self, ep: int) -> Path:
        row = self.episode_row(ep)
        return self.root / self.info["data_path"].format(chunk_index=row["data/chunk_index"],
                                                         file_index=row["data/file_index"])

    def table(self, ep: int, columns: list[str] | None = None):
        """The episode's rows of the data parquet as a pyarrow Table."""
        t = pq.read_table(self.data_file(ep), columns=columns and list(dict.fromkeys(columns + ["episode_index"])),
                          filters=[("episode_index", "=", ep)])
        return t

    def column(self, ep: int, key: str) -> np.ndarray:
        """(T, D) (or (T,) for scalar columns) numpy array of one feature of one episode."""
        col = self.table(ep, [key]).column(key)
        if hasattr(col.type, "list_size"):
            width = col.type.list_size
            flat = pc.list_flatten(col).to_numpy()
            return flat.reshape(-1, width)
        return col.to_numpy()

    def keypoints(self, ep: int) -> np.ndarray:
        """(T, 2, 21, 4) float32 (u, v, d, valid)."""
        return from_flat(self.column(ep, KEYPOINTS_FEATURE))

    def video_file(self, ep: int, key: str) -> Path:
        row = self.episode_row(ep)
        return self.root / self.info["video_path"].format(
            video_key=key, chunk_index=row[f"videos/{key}/chunk_index"], file_index=row[f"videos/{key}/file_index"])

    def video_window(self, ep: int, key: str) -> tuple[int, int]:
        """(first frame, frame count) of the episode inside its concatenated video file."""
        row = self.episode_row(ep)
        start = int(round(row[f"videos/{key}/from_timestamp"] * self.fps))
        return start, int(row["length"])

    def iter_video(self, ep: int, key: str = "observation.images.rgb", start: int = 0,
                   count: int | None = None) -> Iterator[np.ndarray]:
        """Decode the episode's frames ``start .. start+count`` of ``key`` as (H, W, 3) uint8."""
        first, length = self.video_window(ep, key)
        count = length - start if count is None else min(count, length - start)
        yield from iter_frames(self.video_file(ep, key), first + start, count)
