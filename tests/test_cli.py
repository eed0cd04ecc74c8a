"""Bad input to every foundation command: one line naming the file, exit code 2, nothing changed."""

import hashlib

from typer.testing import CliRunner

from skelpipe.cli import app
from skelpipe.synthetic import SyntheticEpisode, write_synthetic

runner = CliRunner()


def one_line_error(result, needle):
    assert result.exit_code == 2, result.output
    lines = [l for l in result.output.splitlines() if l.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in result.output
    return lines[0]


def test_help_lists_every_stage():
    out = runner.invoke(app, ["--help"]).output
    for cmd in ("validate", "pack", "stats", "view"):
        assert cmd in out


def test_missing_and_foreign_folders(tmp_path):
    one_line_error(runner.invoke(app, ["validate", str(tmp_path / "nope")]), "nope")
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("hello")
    one_line_error(runner.invoke(app, ["pack", str(foreign)]), "not a skelpipe dataset")
    one_line_error(runner.invoke(app, ["view", str(foreign), "-o", str(tmp_path / "x.rrd")]), "info.json")
    assert (foreign / "notes.txt").read_text() == "hello"


def test_other_schema_version_is_refused_unchanged(tmp_path):
    root = tmp_path / "d"
    write_synthetic(root, [SyntheticEpisode(4, 0)])
    desc = root / ".skelpipe" / "dataset.json"
    desc.write_text(desc.read_text().replace('"schema_version": 1', '"schema_version": 99'))
    before = hashlib.sha256((root / "meta" / "info.json").read_bytes()).hexdigest()
    one_line_error(runner.invoke(app, ["pack", str(root)]), "schema version 99")
    assert hashlib.sha256((root / "meta" / "info.json").read_bytes()).hexdigest() == before


def test_validate_and_stats(tmp_path):
    root = tmp_path / "d"
    write_synthetic(root, [SyntheticEpisode(4, 0)])
    ok = runner.invoke(app, ["validate", str(root)])
    assert ok.exit_code == 0 and "valid" in ok.output
    (root / "meta" / "stats.json").unlink()
    bad = runner.invoke(app, ["validate", str(root)])
    assert bad.exit_code == 1 and "stats.json" in bad.output
    out = tmp_path / "stats.json"
    res = runner.invoke(app, ["stats", str(root), str(root), "--out", str(out)])
    assert res.exit_code == 0, res.output
    import json
    s = json.loads(out.read_text())
    assert s["count"] == 2 * (4 * 42 - 4 * 4) and len(s["mean"]) == 3
