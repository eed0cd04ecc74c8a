"""What a LeRobot / HF ``datasets`` user reads from datasets the real stages wrote (issue 12)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq


def _data_table(root):
    return pq.read_table(sorted((root / "data").rglob("*.parquet"))[0])


def test_source_timestamp_is_exact_int64_nanoseconds(stage_datasets):
    root = stage_datasets["robot"]
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["features"]["source_timestamp"]["dtype"] == "int64"
    assert info["features"]["source_timestamp"]["info"]["unit"] == "ns"
    col = _data_table(root).column("source_timestamp")
    assert str(col.type) == "int64"
    stamps = col.to_numpy()
    # epoch-like stamps, one distinct value per frame, about one camera period apart
    assert stamps.min() > 10**18
    assert len(np.unique(stamps)) == len(stamps)
    assert np.all(np.diff(stamps) > 0)
    period = np.median(np.diff(stamps))
    assert 0.5 / info["fps"] * 1e9 < period < 2.0 / info["fps"] * 1e9
