"""The episode writer's statistics and its encoder queue: batched statistics equal frame-by-frame
ones bit for bit, and an episode handed over in bursts is byte-identical to one written frame by
frame."""

from __future__ import annotations

import json

import numpy as np
import pytest

from skelpipe.dataset.stats import MAX_SAMPLES, ImageStats, VectorStats
from skelpipe.dataset.work import BURST_BUFFER_BYTES, IMAGES_IN_FLIGHT, Dataset
from skelpipe.keypoints import empty, to_flat, validity_gate
from skelpipe.synthetic import HEIGHT, STATE_NAMES, WIDTH, synthetic_spec


def _one_by_one(dim: int, gate: np.ndarray | None, frames: np.ndarray) -> dict:
    """The statistics the plain way: a Python loop of running sums, as the format defines them."""
    n_el, total, total_sq = np.zeros(dim), np.zeros(dim), np.zeros(dim)
    lo, hi = np.full(dim, np.inf), np.full(dim, -np.inf)
    for x in frames:
        seen = np.ones(dim, bool) if gate is None else np.where(gate >= 0, x[np.maximum(gate, 0)] > 0.5, True)
        v = np.where(seen, x, 0.0)
        n_el += seen
        total += v
        total_sq += v * v
        lo = np.minimum(lo, np.where(seen, x, np.inf))
        hi = np.maximum(hi, np.where(seen, x, -np.inf))
    return {"n_el": n_el, "sum": total, "sumsq": total_sq, "min": lo, "max": hi}


@pytest.mark.parametrize("gated", [False, True])
def test_batched_vector_stats_equal_frame_by_frame_sums_bit_for_bit(gated):
    rng = np.random.default_rng(3)
    frames = rng.normal(size=(2 * MAX_SAMPLES + 77, 168)) * 5.3 + 1.1       # long enough to halve the subsample
    gate = validity_gate() if gated else None
    if gated:
        frames[:, 3::4] = rng.random((len(frames), 42)) > 0.4                # keypoint validities
    batched = VectorStats(168, gate)
    for start in range(0, len(frames), 256):                                 # the writer's parquet batches
        batched.add_many(frames[start:start + 256])
    single = VectorStats(168, gate)
    for x in frames:
        single.add(x)
    whole = VectorStats(168, gate)
    whole.add_many(frames)                                                   # pack's call: one episode at once
    assert json.dumps(whole.result()) == json.dumps(single.result())
    ref = _one_by_one(168, gate, frames)
    for s in (batched, single):
        assert np.array_equal(s.sum, ref["sum"]) and np.array_equal(s.sumsq, ref["sumsq"])  # same order of adds
        assert np.array_equal(s.min, ref["min"]) and np.array_equal(s.max, ref["max"])
        assert np.array_equal(s.n_el, ref["n_el"])
    assert json.dumps(batched.result()) == json.dumps(single.result())
    assert len(batched._samples) <= MAX_SAMPLES + 1


@pytest.mark.parametrize("height,width,flip", [(240, 320, False), (720, 1280, False), (361, 641, False),
                                               (100, 120, False), (480, 640, True)])
def test_image_stats_histogram_counts_the_strided_grid(height, width, flip):
    """The grid read as a view (width a multiple of the step), copied (641 px, 120 px = step 1) or
    from a mirrored frame (negative strides) counts exactly the grid's pixels."""
    rng = np.random.default_rng(4)
    frames = rng.integers(0, 256, (3, height, width, 3), dtype=np.uint8)
    if flip:
        frames = frames[:, :, ::-1]
    stats = ImageStats()
    for f in frames:
        stats.add(f)
    step = max(1, max(height, width) // 150)                                # 320 // 150 = every 2nd pixel
    grid = frames[:, ::step, ::step]
    expected = np.stack([np.bincount(grid[..., c].ravel(), minlength=256) for c in range(3)])
    assert np.array_equal(stats.hist, expected)
    assert stats.result()["count"] == [grid[..., 0].size]


def _write_episode(root, key: str, bursts: int | None) -> None:
    ds = Dataset.create_or_open(root, synthetic_spec())
    writer = ds.writer(key, "id")
    if bursts is not None:
        writer.expect_bursts(bursts)
    rng = np.random.default_rng(5)
    images = rng.integers(0, 256, (40, HEIGHT, WIDTH, 3), dtype=np.uint8)
    rows = [{"observation.keypoints": to_flat(empty(1)[0]), "observation.state": rng.normal(size=len(STATE_NAMES))}
            for _ in range(40)]
    with writer:
        if bursts is None:
            for image, row in zip(images, rows):
                writer.add_frame({"observation.images.rgb": image, **row})
        else:                                                                # chunks, as ingest-robot emits
            for start in range(0, 40, bursts):
                for image, row in zip(images[start:start + bursts], rows[start:start + bursts]):
                    writer.add_frame({"observation.images.rgb": image, **row})


def test_an_episode_handed_over_in_bursts_is_byte_identical(tmp_path):
    _write_episode(tmp_path / "a", "ep", None)
    _write_episode(tmp_path / "b", "ep", 16)
    a = Dataset.create_or_open(tmp_path / "a", synthetic_spec()).episode_dir("ep")
    b = Dataset.create_or_open(tmp_path / "b", synthetic_spec()).episode_dir("ep")
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir()) and "frames.parquet" in names
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_burst_queue_is_bounded_in_bytes(tmp_path):
    ds = Dataset.create_or_open(tmp_path / "ds", synthetic_spec())
    writer = ds.writer("ep", "id")
    writer.expect_bursts(3)
    assert writer.images_in_flight == IMAGES_IN_FLIGHT                      # never below the default
    writer.expect_bursts(10 ** 9)
    assert writer.images_in_flight * HEIGHT * WIDTH * 3 <= BURST_BUFFER_BYTES
    writer.abort()
