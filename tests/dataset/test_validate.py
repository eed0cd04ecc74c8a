"""The validator catches the v3 pitfalls, one line per violated rule."""

import json
import shutil

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from skelpipe.dataset.validate import validate
from skelpipe.synthetic import SyntheticEpisode, write_synthetic


@pytest.fixture
def packed(tmp_path):
    src = tmp_path / "src"
    write_synthetic(src, [SyntheticEpisode(6, 0), SyntheticEpisode(7, 1)])
    plain = tmp_path / "plain"                       # a materialised copy we can break
    for sub in ("meta", "data", "videos"):
        shutil.copytree(src / sub, plain / sub)
    assert validate(plain) == []
    return plain


def edit_info(root, **changes):
    path = root / "meta" / "info.json"
    info = json.loads(path.read_text())
    info.update(changes)
    path.write_text(json.dumps(info))


def test_wrong_version_and_fps(packed):
    edit_info(packed, codebase_version="v2.1", fps=29.97)
    errors = validate(packed)
    assert any("codebase_version" in e for e in errors) and any("fps" in e for e in errors)


def test_tasks_without_pandas_index(packed):
    t = pq.read_table(packed / "meta" / "tasks.parquet").replace_schema_metadata(None)
    pq.write_table(t, packed / "meta" / "tasks.parquet")
    assert any("pandas index" in e for e in validate(packed))


def test_drifting_from_timestamp(packed):
    path = packed / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    t = pq.read_table(path)
    col = "videos/observation.images.rgb/from_timestamp"
    vals = t.column(col).to_pylist()
    vals[1] += 1e-3
    t = t.set_column(t.schema.get_field_index(col), col, pa.array(vals, pa.float64()))
    pq.write_table(t, path)
    assert any("from/to_timestamp" in e for e in validate(packed))


def test_multidimensional_feature_and_slash(packed):
    info = json.loads((packed / "meta" / "info.json").read_text())
    info["features"]["observation.state"]["shape"] = [1, 3]
    info["features"]["bad/name"] = {"dtype": "float32", "shape": [1], "names": None}
    (packed / "meta" / "info.json").write_text(json.dumps(info))
    errors = validate(packed)
    assert any("keep non-video features 1-D" in e for e in errors) and any("'/'" in e for e in errors)


def test_missing_tasks_and_video(packed):
    (packed / "meta" / "tasks.parquet").unlink()
    (packed / "videos" / "observation.images.rgb" / "chunk-000" / "file-000.mp4").unlink()
    errors = validate(packed)
    assert any("tasks.parquet: missing" in e for e in errors)
    assert any("file-000.mp4: missing" in e for e in errors)
