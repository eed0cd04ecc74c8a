"""Every failure listed in issue 12 is one line on stderr and exit code 2 (validate: one line per
violation, exit 1), never a traceback; mutants made with the real writers (PyAV, pyarrow,
safetensors)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from typer.testing import CliRunner

from skelpipe.cli import app
from skelpipe.errors import BadInput
from skelpipe.synthetic import SyntheticEpisode, write_synthetic
from skelpipe.video import VideoWriter, iter_frames, probe

from .helpers import assert_one_line_exit_2, skelpipe

runner = CliRunner()


def one_line(result, *needles, code=2):
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output and "╭" not in result.output, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip() and not ln.startswith("warning:")]
    assert len(lines) == 1, result.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from skelpipe.stages.lift_human import demo_clip

    path = tmp_path_factory.mktemp("clip") / "good.mp4"
    with VideoWriter(path, 640, 360, 25) as vw:
        for frame in iter_frames(demo_clip(), count=20):
            vw.write(frame)
    return path


def _mutants(clip, tmp_path):
    data = clip.read_bytes()
    rng = np.random.default_rng(0)
    out = []
    for i in range(20):
        b = bytearray(data)
        at = len(data) * i // 20
        b[at:at + 1024] = bytes(1024)
        out.append(b)
    for i in range(4):
        out.append(bytearray(data) + rng.integers(0, 256, 100 * 10 ** i, dtype=np.uint8).tobytes())
    paths = []
    for i, b in enumerate(out):
        p = tmp_path / f"mutant{i:02d}.mp4"
        p.write_bytes(bytes(b))
        paths.append(p)
    return paths


def test_damaged_mp4s_decode_fully_or_fail_with_bad_input(clip, tmp_path):
    failed = []
    for path in _mutants(clip, tmp_path):
        try:
            probe(path)
            assert sum(1 for _ in iter_frames(path)) > 0
        except BadInput as exc:
            assert str(path) in exc.one_line()
            failed.append(path)
    assert failed, "no mutant was damaged enough to fail"


def test_lift_human_on_a_damaged_mp4_is_one_line(clip, tmp_path):
    pytest.importorskip("mediapipe")
    pytest.importorskip("hand_tracking")
    data = bytearray(clip.read_bytes())
    frames_at = len(data) * 3 // 20                          # inside the frame data: the decoder gives up
    data[frames_at:frames_at + 1024] = bytes(1024)
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(bytes(data))
    with pytest.raises(BadInput):
        list(iter_frames(bad))
    proc = skelpipe("lift-human", bad, "-o", tmp_path / "out", "--hand-size", "0.18", "-q")
    assert_one_line_exit_2(proc, str(bad), "damaged")
    assert not (tmp_path / "out").exists()


def test_zero_frame_mp4_says_it_has_no_frames(tmp_path):
    import av

    path = tmp_path / "empty.mp4"
    with av.open(str(path), "w", format="mp4") as c:
        s = c.add_stream("libx264", rate=25)
        s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
        c.start_encoding()
    one_line(runner.invoke(app, ["lift-human", str(path), "-o", str(tmp_path / "o"), "--hand-size", "0.18"]),
             str(path), "has no frames")


def test_unwritable_and_too_long_output_paths(tmp_path):
    root = write_synthetic(tmp_path / "d", [SyntheticEpisode(5, 0)]).root
    too_long = tmp_path / ("x" * 300) / "stats.json"
    one_line(runner.invoke(app, ["stats", str(root), "--out", str(too_long)]), "File name too long")
    one_line(runner.invoke(app, ["stats", str(root), "--out", "/proc/skelpipe/stats.json"]), "/proc/skelpipe")
    one_line(runner.invoke(app, ["demo", "--out", str(tmp_path / ("y" * 300))]), "File name too long")
    if os.geteuid() != 0:                                    # root ignores permissions
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        one_line(runner.invoke(app, ["stats", str(root), "--out", str(ro / "s.json")]), "Permission denied")


def test_stats_out_a_directory(tmp_path):
    root = write_synthetic(tmp_path / "d", [SyntheticEpisode(5, 0)]).root
    target = tmp_path / "folder"
    target.mkdir()
    one_line(runner.invoke(app, ["stats", str(root), "--out", str(target)]), str(target), "is a folder")
    assert list(tmp_path.glob(".*tmp")) == [] and list(target.iterdir()) == []


def test_view_episode_out_of_range(tmp_path):
    root = write_synthetic(tmp_path / "d", [SyntheticEpisode(5, 0)]).root
    one_line(runner.invoke(app, ["view", str(root), "--episode", "99", "-o", str(tmp_path / "x.rrd")]),
             "episode 99", "has 1 episode")


def test_demo_out_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    one_line(runner.invoke(app, ["demo", "--out", str(f)]), str(f), "not a folder")


@pytest.mark.parametrize("argv, needle", [
    (["ingest-robot", "b.mcap", "-e", "fr3_xhand", "-o", "o", "--workers", "0"], "--workers"),
    (["ingest-robot", "b.mcap", "-e", "fr3_xhand", "-o", "o", "--fps", "0"], "--fps"),
    (["lift-human", "c.mp4", "-o", "o", "--hand-size", "0.18", "--num-hands", "3"], "--num-hands"),
    (["pack", "d", "--no-such-option"], "--no-such-option"),
])
def test_option_errors_are_one_line(argv, needle):
    line = one_line(runner.invoke(app, argv), needle)
    assert line.startswith("skelpipe: error: ")


def test_validate_reports_corrupt_files_and_every_class_of_violation(tmp_path):
    root = write_synthetic(tmp_path / "d", [SyntheticEpisode(6, i) for i in range(2)]).root
    meta = root / "meta"
    info = json.loads((meta / "info.json").read_text())
    info["features"]["observation.state"]["shape"] = [3, 1]   # a bad shape ...
    info["total_frames"] += 5                                 # ... must not hide a total_frames error
    (meta / "info.json").unlink()
    (meta / "info.json").write_text(json.dumps(info))
    data = next((root / "data").glob("chunk-*/file-*.parquet"))
    raw = data.read_bytes()
    data.unlink()
    data.write_bytes(raw[: len(raw) // 2])                    # a corrupt data parquet
    result = runner.invoke(app, ["validate", str(root)])
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    out = result.output
    assert "observation.state" in out and "shape" in out
    assert "total_frames" in out
    assert f"{data.relative_to(root)}: unreadable or corrupt" in out

    episodes = next((meta / "episodes").glob("chunk-*/file-*.parquet"))
    raw = episodes.read_bytes()
    episodes.unlink()
    episodes.write_bytes(b"\x00" * 16 + raw[16:])             # and a corrupt episodes parquet
    result = runner.invoke(app, ["validate", str(root)])
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert f"{episodes.relative_to(root)}: unreadable or corrupt" in result.output
    assert f"{data.relative_to(root)}: unreadable or corrupt" in result.output


def _fake_run(tmp_path):
    """A run folder with a real run.json and real safetensors weights of the tiny preset."""
    from safetensors.torch import save_file

    from skelwam_model.modeling.model import SkelWAM
    from skelwam_model.training.train import build_model_config, to_json

    cfg = build_model_config("tiny", 8)
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"model": to_json(cfg)}))
    save_file({k: v.contiguous() for k, v in SkelWAM(cfg).state_dict().items()}, str(run / "model.safetensors"))
    return run


def test_predict_with_damaged_runs(tmp_path):
    import torch

    torch.set_num_threads(1)
    ds = write_synthetic(tmp_path / "d", [SyntheticEpisode(5, 0)]).root
    run = _fake_run(tmp_path)
    args = ["predict", str(run), "--dataset", str(ds), "--episode", "0", "--frame", "0"]
    weights = run / "model.safetensors"
    raw = weights.read_bytes()
    weights.write_bytes(raw[: len(raw) // 2])
    one_line(runner.invoke(app, args), str(weights), "truncated")
    weights.unlink()
    one_line(runner.invoke(app, args), str(run), "no trained weights")
    ckpt = run / "checkpoints" / "step_0000001"
    ckpt.mkdir(parents=True)
    (ckpt / "state.json").write_text("{}")
    (run / "checkpoints" / "latest").write_text(ckpt.name + "\n")
    one_line(runner.invoke(app, args), str(ckpt / "model.safetensors"), "not found")
    (run / "run.json").write_text('{"model": {"clip": [1, 2')
    one_line(runner.invoke(app, args), "run.json", "unreadable run description")
    (run / "run.json").write_text('{"model": {"clip": {}}}')
    one_line(runner.invoke(app, args), "run.json", "model section unusable")


def test_train_resume_with_nothing_to_resume(tmp_path):
    root = write_synthetic(tmp_path / "d", [SyntheticEpisode(5, 0)]).root
    one_line(runner.invoke(app, ["train", "--robot", str(root), "--out", str(tmp_path / "run"), "--steps", "1",
                                 "--resume"]), "nothing to resume")
    assert not (tmp_path / "run" / "run.json").exists()


def test_train_on_an_empty_dataset_says_it_has_no_episodes(tmp_path):
    root = write_synthetic(tmp_path / "d", []).root
    one_line(runner.invoke(app, ["train", "--robot", str(root), "--out", str(tmp_path / "run"), "--steps", "1"]),
             str(root), "no episodes")
