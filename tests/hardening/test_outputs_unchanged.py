"""Refactors change no output (issue 22): the demo run by a fixed earlier commit's code and by this
checkout's code, one after the other in the same folder on the same machine, writes the same bytes.

Every file the demo leaves is compared (datasets, their work areas and caches, the run, its
checkpoints, the prediction and the evaluation) except the Rerun recordings, which carry a random
recording id and the wall clock, and the per-step ``wall_s`` of ``metrics.jsonl``. One change is
deliberate: the dataset cards (``README.md``) gained ``license:`` in their front matter when they
became ``huggingface_hub.DatasetCard`` s (issue 23); cards are compared without it, every other
field and the text as they are. Another: frame tables (``frames.parquet``, ``data/*.parquet``) no
longer dictionary-encode their float columns (issue 23: 7x faster writes, a third smaller files);
parquet files are compared by schema, values and row groups. Running both in
one folder keeps absolute paths (recorded in provenance) equal; running both here keeps the float
results of one CPU. The commit is read from this clone's git history (skipped, with the reason,
where it is absent, e.g. a shallow clone or a source archive).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tarfile
from io import BytesIO
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: the last commit before the issue-22 restructuring (its behaviour: every earlier stage's bytes)
BASELINE_COMMIT = "76753131f04280d10238d2a60b69539ea9bbf38f"
#: the demo's entry point is ``run`` at the baseline commit, ``run_demo`` after it
DEMO = ("import sys, torch; torch.set_num_threads(1); from pathlib import Path; "
        "import skelpipe.stages.demo as demo; "
        "entry = getattr(demo, 'run_demo', None) or demo.run; "
        "entry(demo.DemoConfig(Path(sys.argv[1]), workers=1, quiet=True, train_steps=3))")


def baseline_source(dest: Path) -> Path:
    """The baseline commit's packages and fixtures, extracted under ``dest``."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("no git checkout: the baseline commit cannot be read")
    if subprocess.run(["git", "-C", str(ROOT), "cat-file", "-e", BASELINE_COMMIT + "^{commit}"],
                      capture_output=True).returncode:
        pytest.skip(f"commit {BASELINE_COMMIT[:10]} is not in this clone's history (shallow clone?)")
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", BASELINE_COMMIT,
                              "skelpipe", "skelwam_model", "fixtures"], capture_output=True, check=True).stdout
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(dest, filter="data")
    return dest


def demo_digests(source: Path, out: Path) -> dict[str, str]:
    """Run the demo with the code in ``source`` into ``out``; sha256 of every compared file."""
    shutil.rmtree(out, ignore_errors=True)
    env = {**os.environ, "PYTHONPATH": str(source)}
    subprocess.run([sys.executable, "-c", DEMO, str(out)], env=env, check=True, cwd=out.parent,
                   capture_output=True)
    digests = {}
    for path in sorted(p for p in out.rglob("*") if p.is_file() and p.suffix != ".rrd"):
        data = (safetensors_canonical(path) if path.suffix == ".safetensors" else
                parquet_canonical(path) if path.suffix == ".parquet" else path.read_bytes())
        if path.name == "README.md":
            data = card_without_license(data)
        if path.name == "metrics.jsonl":
            rows = [json.loads(line) for line in data.decode().splitlines()]
            data = json.dumps([{k: v for k, v in r.items() if k != "wall_s"} for r in rows]).encode()
        # the bundled fixtures' path (provenance of the demo clip) names the code's own folder
        data = data.replace(str(source / "fixtures").encode(), b"<fixtures>")
        digests[str(path.relative_to(out))] = hashlib.sha256(data).hexdigest()
    return digests


def parquet_canonical(path: Path) -> bytes:
    """A parquet file's schema (with its metadata), values and row groups, not its encoding: frame
    tables dropped the dictionary pages of their float columns (issue 23)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as stream:
        stream.write_table(table)
    meta = pq.ParquetFile(path).metadata
    groups = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
    return sink.getvalue().to_pybytes() + json.dumps(groups).encode()


def card_without_license(data: bytes) -> bytes:
    """A dataset card's front matter without ``license`` (canonical JSON), then its text."""
    from huggingface_hub import DatasetCard

    card = DatasetCard(data.decode())
    fields = {k: v for k, v in card.data.to_dict().items() if k != "license"}
    return json.dumps(fields, sort_keys=True).encode() + b"\0" + card.text.encode()


def safetensors_canonical(path: Path) -> bytes:
    """Tensors and metadata in a fixed order: safetensors writes a metadata map of several keys in
    hash order, which differs from process to process (the baseline's cache entries; since then
    the caches keep their map as canonical JSON under one key, ``skelpipe``, compared here as the
    map it holds)."""
    from safetensors import safe_open

    with safe_open(str(path), "np") as f:
        meta = f.metadata() or {}
        if set(meta) == {"skelpipe"}:
            meta = json.loads(meta["skelpipe"])
        parts = [json.dumps(meta, sort_keys=True).encode()]
        for key in sorted(f.keys()):
            t = f.get_tensor(key)
            parts += [key.encode(), str(t.dtype).encode(), str(t.shape).encode(), t.tobytes()]
    return b"\0".join(parts)


@pytest.mark.slow
def test_the_demo_writes_the_same_bytes_as_the_baseline_commit(tmp_path):
    base = demo_digests(baseline_source(tmp_path / "baseline"), tmp_path / "demo")
    head = demo_digests(ROOT, tmp_path / "demo")
    assert sorted(head) == sorted(base), "the demo writes other files than the baseline commit"
    changed = [name for name in base if head[name] != base[name]]
    assert not changed, f"{len(changed)} files differ from the baseline commit's, e.g. {changed[:5]}"
    assert any(n.endswith("model.safetensors") for n in base) and any(n.endswith(".mp4") for n in base)
