"""Streaming per-episode feature statistics and their aggregation (LeRobot v3 ``stats``).

Vectors: exact min, max, mean, std, count per element; quantiles q01..q99 from a deterministic
stride subsample of at most ``MAX_SAMPLES`` frames. A *gated* vector (``observation.keypoints``)
counts an element only in frames where its gate element (the keypoint's ``valid``) is 1; an
element never measured gets mean 0, std 1, min = max = quantiles = 0 (the identity normaliser of
the zeros stored there). Videos: per channel over all pixels of a
strided grid of every frame, scaled to [0, 1]; quantiles exact from 256-bin histograms.
Aggregation over episodes follows lerobot: min of mins, max of maxes, count-weighted mean,
parallel-variance std, quantiles as count-weighted means (documented as approximate).

The model's normalisation statistics live here too: :class:`KeypointStats` (u, v, d over the
valid keypoints of human and robot data together), :class:`ActionNorm` (per-dimension action
mean / std of the robot data) and their computation from packed datasets.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import BadInput
from ..keypoints import valid_points
from .reader import DatasetReader

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_NAMES = ("q01", "q10", "q50", "q90", "q99")
MAX_SAMPLES = 2048


class VectorStats:
    """Accumulates stats of a (D,) feature frame by frame in O(D * MAX_SAMPLES) memory.

    gate: optional (D,) int; element i is counted only where ``x[gate[i]] > 0.5`` (-1: always).
    ``count`` stays the number of frames (LeRobot's shape (1,)).
    """

    BLOCK = 256  # frames per vectorised step of add_many

    def __init__(self, dim: int, gate: np.ndarray | None = None):
        self.n = 0
        self.gate = None if gate is None else np.asarray(gate, dtype=np.int64)
        self.n_el = np.zeros(dim, dtype=np.int64)
        self.sum = np.zeros(dim)
        self.sumsq = np.zeros(dim)
        self.min = np.full(dim, np.inf)
        self.max = np.full(dim, -np.inf)
        self._samples: list[np.ndarray] = []
        self._stride = 1

    def add(self, x: np.ndarray) -> None:
        """One (D,) frame."""
        self.add_many(np.asarray(x, dtype=np.float64).reshape(1, -1))

    def add_many(self, xs: np.ndarray) -> None:
        """Add (T, D) frames in order. Vectorised over blocks of ``BLOCK`` frames (so the
        temporaries stay bounded in T), and equal bit for bit to adding them one by one: sums
        accumulate strictly in frame order (``np.add.accumulate``, not a pairwise sum)."""
        xs = np.asarray(xs).reshape(-1, len(self.sum))
        for start in range(0, len(xs), self.BLOCK):
            self._add_block(np.asarray(xs[start:start + self.BLOCK], dtype=np.float64))

    def _add_block(self, xs: np.ndarray) -> None:
        if not len(xs):
            return
        if self.gate is not None:
            measured = np.where(self.gate >= 0, xs[:, np.maximum(self.gate, 0)] > 0.5, True)   # (T, D)
            self.n_el += measured.sum(0)
            lo, hi = np.where(measured, xs, np.inf), np.where(measured, xs, -np.inf)
            xs = np.where(measured, xs, np.nan)
        else:
            self.n_el += len(xs)
            lo = hi = xs
        for i in range(len(xs)):
            if (self.n + i) % self._stride == 0:
                self._samples.append(xs[i].copy())
                if len(self._samples) > MAX_SAMPLES:
                    self._samples = self._samples[::2]
                    self._stride *= 2
        self.n += len(xs)
        x = np.nan_to_num(xs, nan=0.0) if self.gate is not None else xs
        self.sum = np.add.accumulate(np.concatenate([self.sum[None], x]), axis=0)[-1]
        self.sumsq = np.add.accumulate(np.concatenate([self.sumsq[None], x * x]), axis=0)[-1]
        np.minimum(self.min, lo.min(0), out=self.min)
        np.maximum(self.max, hi.max(0), out=self.max)

    def result(self) -> dict[str, list[float]]:
        if self.n == 0:
            return {}
        if self.gate is None:
            mean = self.sum / self.n
            std = np.sqrt(np.maximum(self.sumsq / self.n - mean * mean, 0.0))
            q = np.quantile(np.stack(self._samples), QUANTILES, axis=0)
            out = {"min": self.min, "max": self.max, "mean": mean, "std": std}
        else:
            seen = self.n_el > 0
            n = np.maximum(self.n_el, 1)
            mean = np.where(seen, self.sum / n, 0.0)
            std = np.where(seen, np.sqrt(np.maximum(self.sumsq / n - mean * mean, 0.0)), 1.0)
            samples = np.stack(self._samples)
            samples[:, ~seen] = 0.0
            sampled = ~np.isnan(samples).all(axis=0)  # a rare measurement may miss the subsample
            samples[:, ~sampled] = np.where(seen, self.sum / n, 0.0)[~sampled]
            q = np.nanquantile(samples, QUANTILES, axis=0)
            out = {"min": np.where(seen, self.min, 0.0), "max": np.where(seen, self.max, 0.0),
                   "mean": mean, "std": std}
        out.update({name: q[i] for i, name in enumerate(QUANTILE_NAMES)})
        res = {k: [float(v) for v in np.asarray(val).reshape(-1)] for k, val in out.items()}
        res["count"] = [int(self.n)]
        return res


class ImageStats:
    """Per-channel stats of RGB frames, pixels on a strided grid (about 150 px across)."""

    def __init__(self, target: int = 150):
        self.target = target
        self.hist = np.zeros((3, 256), dtype=np.int64)

    def add(self, rgb: np.ndarray) -> None:
        """One (H, W, 3) uint8 frame (OpenCV's histogram: C code that releases the GIL, so the
        encoder thread that calls it does not hold up the caller)."""
        import cv2  # here: the stats stage itself never draws frames

        grid = self.grid(rgb)
        for c in range(3):
            self.hist[c] += cv2.calcHist([grid], [c], None, [256], [0, 256]).reshape(256).astype(np.int64)

    def grid(self, rgb: np.ndarray) -> np.ndarray:
        """The pixels on the grid (every ``step``-th row and column) as an image whose channels 0,
        1, 2 are their R, G, B. Where the width is a multiple of the step it is a view, not a copy
        (copying the strided grid cost more than the histograms): each grid row read as
        ``W / step`` pixels of ``3 * step`` channels, the first three of which are the grid pixel's."""
        step = max(1, max(rgb.shape[0], rgb.shape[1]) // self.target)
        width = rgb.shape[1]
        if step == 1 or width % step or rgb.strides[1:] != (3, 1):
            return np.ascontiguousarray(rgb[::step, ::step])
        rows = rgb[::step]
        return np.lib.stride_tricks.as_strided(rows, (rows.shape[0], width // step, 3 * step),
                                               (rows.strides[0], 3 * step, 1), writeable=False)

    def result(self) -> dict[str, list]:
        n = int(self.hist[0].sum())
        if n == 0:
            return {}
        levels = np.arange(256) / 255.0
        mean = (self.hist * levels).sum(1) / n
        var = (self.hist * levels**2).sum(1) / n - mean**2
        cdf = np.cumsum(self.hist, axis=1) / n
        out: dict[str, Any] = {
            "min": levels[np.argmax(self.hist > 0, axis=1)],
            "max": levels[255 - np.argmax(self.hist[:, ::-1] > 0, axis=1)],
            "mean": mean, "std": np.sqrt(np.maximum(var, 0)),
        }
        for q, name in zip(QUANTILES, QUANTILE_NAMES):
            out[name] = levels[np.argmax(cdf >= q, axis=1)]
        res = {k: [[[float(v)]] for v in val] for k, val in out.items()}  # shape (3, 1, 1)
        res["count"] = [n]
        return res


def aggregate(per_episode: list[dict[str, list]]) -> dict[str, Any]:
    """Combine per-episode stats of one feature (any shape; count has shape (1,))."""
    per_episode = [s for s in per_episode if s]
    if not per_episode:
        return {}
    counts = np.array([s["count"][0] for s in per_episode], dtype=np.float64)
    arr = {k: np.array([s[k] for s in per_episode], dtype=np.float64) for k in per_episode[0] if k != "count"}
    return aggregate_arrays(counts, arr)


def aggregate_arrays(counts: np.ndarray, arr: dict[str, np.ndarray]) -> dict[str, Any]:
    """:func:`aggregate` of N parts given as arrays: ``counts`` (N,) float64 frames per part,
    ``arr[stat]`` (N, *shape) float64 for min, max, mean, std and the quantiles. Combining parts
    that are themselves aggregates gives the aggregate of all their episodes (min of mins, max of
    maxes, count-weighted means, the parallel-variance std): equal up to float64 rounding."""
    w = (counts / counts.sum()).reshape((-1,) + (1,) * (arr["mean"].ndim - 1))
    mean = (w * arr["mean"]).sum(0)
    var = (w * (arr["std"] ** 2 + (arr["mean"] - mean) ** 2)).sum(0)
    out: dict[str, Any] = {"min": arr["min"].min(0), "max": arr["max"].max(0), "mean": mean,
                           "std": np.sqrt(np.maximum(var, 0))}
    for name in QUANTILE_NAMES:
        out[name] = (w * arr[name]).sum(0)
    res = {k: np.asarray(v).tolist() for k, v in out.items()}
    res["count"] = [int(counts.sum())]
    return res


def array_stats(x: np.ndarray) -> dict[str, list]:
    """Stats of a whole (T,) or (T, D) array at once (used for the small default columns)."""
    x = np.asarray(x, dtype=np.float64)
    x = x.reshape(len(x), -1)
    if len(x) == 0:
        return {}
    q = np.quantile(x, QUANTILES, axis=0)
    out = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0)}
    out.update({name: q[i] for i, name in enumerate(QUANTILE_NAMES)})
    res = {k: [float(v) for v in val] for k, val in out.items()}
    res["count"] = [int(len(x))]
    return res


# ---- normalisation statistics of the model ----------------------------------------------------

@dataclass(frozen=True)
class KeypointStats:
    """Fixed standardisation statistics for ``(u, v, d)``, shared by human and robot data.

    mean, std: (3,) float64 for u (unitless), v (unitless), d (metres); count: valid points used.
    """

    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    count: int = 0

    @staticmethod
    def from_points(uvd: np.ndarray, min_std: float = 1e-6) -> KeypointStats:
        """From (N, 3) valid points (u, v, d)."""
        uvd = np.asarray(uvd, dtype=np.float64).reshape(-1, 3)
        if len(uvd) == 0:
            return KeypointStats((0.5, 0.5, 1.0), (1.0, 1.0, 1.0), 0)
        mean = uvd.mean(axis=0)
        std = np.maximum(uvd.std(axis=0), min_std)
        return KeypointStats(tuple(map(float, mean)), tuple(map(float, std)), int(len(uvd)))

    @staticmethod
    def combine(parts: list[KeypointStats]) -> KeypointStats:
        """Pool several statistics exactly (count-weighted mean, parallel variance)."""
        parts = [p for p in parts if p.count > 0]
        if not parts:
            return KeypointStats.from_points(np.zeros((0, 3)))
        n = np.array([p.count for p in parts], dtype=np.float64)
        means = np.array([p.mean for p in parts])
        vars_ = np.array([p.std for p in parts]) ** 2
        total = n.sum()
        mean = (n[:, None] * means).sum(0) / total
        var = (n[:, None] * (vars_ + (means - mean) ** 2)).sum(0) / total
        return KeypointStats(tuple(map(float, mean)), tuple(map(float, np.sqrt(var))), int(total))

    def to_json(self) -> dict:
        return {"channels": ["u", "v", "d"], "units": ["1", "1", "m"],
                "mean": list(self.mean), "std": list(self.std), "count": self.count}

    @staticmethod
    def from_json(obj: dict) -> KeypointStats:
        return KeypointStats(tuple(obj["mean"]), tuple(obj["std"]), int(obj.get("count", 0)))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=2) + "\n")

    @staticmethod
    def load(path: str | Path) -> KeypointStats:
        return KeypointStats.from_json(json.loads(Path(path).read_text()))


def keypoint_stats_of(root: Path) -> KeypointStats:
    """Keypoint (u, v, d) stats over the valid points of one packed dataset."""
    reader = DatasetReader(root)
    ks = reader.skelpipe.get("keypoint_stats")
    if ks is not None:
        return KeypointStats.from_json(ks)
    parts = [KeypointStats.from_points(valid_points(reader.keypoints(ep))) for ep in range(reader.num_episodes)]
    return KeypointStats.combine(parts)


@dataclass(frozen=True)
class ActionNorm:
    """Per-dimension standardisation of the robot actions, in the dataset's units.

    names: one per dimension; mean, std: (D,) in the dataset's units (e.g. m, rad)."""

    names: tuple[str, ...]
    mean: tuple[float, ...]
    std: tuple[float, ...]
    unit: str | None = None

    def normalise(self, actions: np.ndarray) -> np.ndarray:
        return ((np.asarray(actions, np.float64) - self.mean) / np.asarray(self.std)).astype(np.float32)

    def denormalise(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, np.float64) * self.std + np.asarray(self.mean)).astype(np.float32)

    @staticmethod
    def from_datasets(roots: Sequence[Path], min_std: float = 1e-3) -> ActionNorm:
        """Pooled mean / std of ``action`` over every episode of ``roots`` (same names required)."""
        names, unit = None, None
        n, total, total_sq = 0, None, None
        for root in roots:
            reader = DatasetReader(root)
            feat = reader.info["features"].get("action")
            if feat is None:
                raise BadInput(root, "robot dataset has no 'action' feature")
            these = tuple(feat.get("names") or [str(i) for i in range(feat["shape"][0])])
            if names is not None and these != names:
                raise BadInput(root, f"action names differ from {roots[0]} ({len(these)} vs {len(names)} "
                                     "dimensions or other names): datasets of one run need one action space")
            names, unit = these, (feat.get("info") or {}).get("unit") or feat.get("unit")
            for ep in range(reader.num_episodes):
                a = reader.column(ep, "action").astype(np.float64)
                n += len(a)
                total = a.sum(0) if total is None else total + a.sum(0)
                total_sq = (a ** 2).sum(0) if total_sq is None else total_sq + (a ** 2).sum(0)
        if not n:
            raise BadInput(roots[0] if roots else None, "robot datasets hold no action rows")
        mean = total / n
        std = np.maximum(np.sqrt(np.maximum(total_sq / n - mean ** 2, 0.0)), min_std)
        return ActionNorm(names, tuple(map(float, mean)), tuple(map(float, std)), unit)

    def to_json(self) -> dict:
        return {"names": list(self.names), "mean": list(self.mean), "std": list(self.std), "unit": self.unit}

    @staticmethod
    def from_json(obj: dict) -> ActionNorm:
        return ActionNorm(tuple(obj["names"]), tuple(obj["mean"]), tuple(obj["std"]), obj.get("unit"))
