"""Bad input to every command: one line naming the file and the problem, exit code 2, no
traceback, and nothing already written changed."""

import hashlib

import pytest
from typer.testing import CliRunner

from skelpipe.cli import app
from skelpipe.commands import user_errors
from skelpipe.stages.configs import IngestRobotConfig, PushConfig
from skelwam_model.training.config import TrainConfig

runner = CliRunner()


def assert_one_line_error(result, *needles):
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip() and not line.startswith("warning:")]
    assert len(lines) == 1, result.output
    assert "Traceback" not in result.output
    for needle in needles:
        assert needle in lines[0], lines[0]


def digest(folder):
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("argv", [
    ["ingest-robot", "{missing}", "--embodiment", "fr3_xhand", "--out", "{out}"],
    ["lift-human", "{missing}", "--hand-size", "0.18", "--out", "{out}"],
    ["render-overlay", "{missing}"],
    ["encode", "{missing}"],
    ["train", "--robot", "{missing}", "--out", "{out}", "--steps", "1"],
    ["predict", "{missing}", "--dataset", "{missing}", "--episode", "0", "--frame", "0"],
    ["train-vae", "{missing}", "--out", "{out}"],
    ["evaluate", "{missing}", "--dataset", "{missing}", "--out", "{out}"],
    ["view", "{missing}", "-o", "{out}.rrd"],
    ["validate", "{missing}"],
    ["stats", "{missing}", "--out", "{out}.json"],
    ["pack", "{missing}"],
])
def test_missing_input_is_one_line_exit_2(tmp_path, argv):
    missing = tmp_path / "no_such_input"
    out = tmp_path / "out"
    args = [a.format(missing=missing, out=out) for a in argv]
    assert_one_line_error(runner.invoke(app, args), "no_such_input")
    assert not out.exists()


def test_file_of_the_wrong_kind(tmp_path):
    fake = tmp_path / "notes.mcap"
    fake.write_text("this is not a recording")
    assert_one_line_error(runner.invoke(app, ["ingest-robot", str(fake), "--embodiment", "fr3_xhand",
                                              "--out", str(tmp_path / "r")]), "notes.mcap")
    clip = tmp_path / "clip.mp4"
    clip.write_bytes(b"\x00" * 1000)
    assert_one_line_error(runner.invoke(app, ["lift-human", str(clip), "--hand-size", "0.18",
                                              "--out", str(tmp_path / "h")]), "clip.mp4")
    assert not (tmp_path / "r").exists() and not (tmp_path / "h").exists()


def test_hand_size_in_centimetres_is_refused(tmp_path):
    result = runner.invoke(app, ["lift-human", "x.mp4", "--hand-size", "18", "--out", str(tmp_path / "h")])
    assert_one_line_error(result, "centimetres")


def test_foreign_output_folder_is_left_alone(stage_datasets, tmp_path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("mine")
    from skelpipe.stages.lift_human import demo_clip

    result = runner.invoke(app, ["lift-human", str(demo_clip()), "--hand-size", "0.18", "--out", str(foreign)])
    assert_one_line_error(result, "foreign", "not a skelpipe dataset")
    assert digest(foreign) == {"keep.txt": hashlib.sha256(b"mine").hexdigest()}
    # a robot dataset is not a valid output for human episodes (other schema): unchanged
    robot = stage_datasets["robot"]
    before = digest(robot)
    result = runner.invoke(app, ["lift-human", str(demo_clip()), "--hand-size", "0.18", "--out", str(robot)])
    assert_one_line_error(result, "different schema")
    assert digest(robot) == before


def test_dataset_of_another_schema_version(stage_datasets):
    robot = stage_datasets["robot"]
    desc = robot / ".skelpipe" / "dataset.json"
    desc.write_text(desc.read_text().replace('"schema_version": 1', '"schema_version": 7'))
    before = digest(robot)
    for argv in (["render-overlay", str(robot)], ["pack", str(robot)], ["encode", str(robot)]):
        assert_one_line_error(runner.invoke(app, argv), "schema version 7")
    assert digest(robot) == before


@pytest.mark.parametrize("config,needle", [(PushConfig, "files already committed stay on the Hub"),
                                           (TrainConfig, "rerun with --resume"),
                                           (IngestRobotConfig, "finished episodes are kept")])
def test_ctrl_c_is_exit_130_with_what_the_command_keeps(config, needle, capsys):
    """Ctrl-C in a command: exit status 130 and one line saying what a rerun does for that command."""
    import typer

    def interrupted() -> None:
        raise KeyboardInterrupt

    with pytest.raises(typer.Exit) as exit_info:
        user_errors(interrupted, config)()
    assert exit_info.value.exit_code == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("skelpipe: interrupted; ") and needle in err[0]
