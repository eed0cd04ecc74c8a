"""The configs are the CLI (issue 22): a generated command has one option per config field, with
the field's help; the command line, YAML and Python build the same config through one
validation path, whose errors are one line naming the option."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from skelpipe.cli import app
from skelpipe.config import cli_form
from skelpipe.errors import BadConfig
from skelpipe.execution.options import ExecutorOptions
from skelpipe.stages.configs import EncodeConfig, IngestRobotConfig, LiftHumanConfig, PushConfig, RenderOverlayConfig

runner = CliRunner()
COMMANDS = {"ingest-robot": IngestRobotConfig, "lift-human": LiftHumanConfig, "render-overlay": RenderOverlayConfig,
            "encode": EncodeConfig, "push": PushConfig}


def _flat(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_field_is_an_option_with_its_help(name):
    shown = _flat(runner.invoke(app, [name, "--help"], terminal_width=400).output)
    executor = "executor" in COMMANDS[name].model_fields
    for config in (COMMANDS[name], ExecutorOptions) if executor else (COMMANDS[name],):
        for field, info in (config.model_fields | config.cli_inputs).items():
            form = cli_form(info)
            if not form.get("cli") or field in ("executor", "workers") and config is ExecutorOptions:
                continue
            if config is not ExecutorOptions and field == "executor":
                assert "--executor-config" in shown
                continue
            if not form.get("argument"):
                assert (form.get("flag") or "--" + field.replace("_", "-")) in shown, (name, field)
            assert _flat(info.description) in shown, (name, field)


def test_command_line_and_python_build_the_same_config(tmp_path, monkeypatch):
    built = []
    monkeypatch.setattr("skelpipe.stages.render_overlay.run_render_overlay", built.append)
    yaml = tmp_path / "executor.yaml"
    yaml.write_text("executor: slurm\npartition: cpu\ntasks: 8\n")
    out = runner.invoke(app, ["render-overlay", str(tmp_path), "--size", "64", "--shard", "1/4", "-j", "3",
                              "--executor-config", str(yaml), "--tasks", "16"])
    assert out.exit_code == 0, out.output
    expected = RenderOverlayConfig(tmp_path, size=64, shard=(1, 4), workers=3,
                                   executor=ExecutorOptions(executor="slurm", partition="cpu", tasks=16, workers=3))
    assert built == [expected] and (expected.width, expected.height) == (64, 64)


@pytest.mark.parametrize("argv, line", [
    (["render-overlay", "d", "--size", "63"], "size: must be a positive even number of pixels"),
    (["render-overlay", "d", "--shard", "4/4"], "shard: 4/4: need 0 <= I < N"),
    (["encode", "d", "--preset", "huge"], "preset: one of"),
    (["ingest-robot", "b.mcap", "-e", "x", "-o", "o", "--codec", "vp9"], "--codec must be h264 or av1"),
    (["render-overlay", "d", "--executor", "slurm"], "partition: --executor slurm needs a partition"),
    (["push", "d", "--repo-id", "lab"], "repo-id: ORG/NAME of a Hub dataset repository"),
    (["push", "d", "--repo-id", "lab/x", "--license", "CC BY"], "license: a Hub license id"),
])
def test_a_bad_option_is_one_line_naming_it(argv, line):
    out = runner.invoke(app, argv)
    assert out.exit_code == 2 and line in out.output and out.output.strip().count("\n") == 0, out.output


def test_folded_inputs_set_the_nested_settings(tmp_path, monkeypatch):
    built = []
    monkeypatch.setattr("skelpipe.stages.lift_human.run_lift_human", built.append)
    clip = tmp_path / "c.mp4"
    out = runner.invoke(app, ["lift-human", str(clip), "-o", str(tmp_path / "o"), "--hand-size", "left=0.17,right=0.19",
                              "--estimator", "replay", "--detections", str(tmp_path / "d.json"), "--num-hands", "1",
                              "--allow-unmatched", "--smoothness", "0"])
    assert out.exit_code == 0, out.output
    (cfg,) = built
    assert (cfg.hand_size.left_m, cfg.hand_size.right_m) == (0.17, 0.19)
    assert cfg.estimator_options.detections == tmp_path / "d.json" and cfg.estimator_options.num_hands == 1
    assert cfg.estimator_options.extra == (("allow_unmatched", True),) and cfg.lift.smoothness_m is None
    default = runner.invoke(app, ["lift-human", str(clip), "-o", str(tmp_path / "o"), "--hand-size", "0.18"])
    assert default.exit_code == 0 and built[1].lift == LiftHumanConfig(clips=(clip,), out=tmp_path, hand_size=0.18).lift


def test_yaml_executor_config_errors_name_the_file(tmp_path):
    bad = tmp_path / "executor.yaml"
    bad.write_text("executor: ray\npartiton: cpu\n")
    out = runner.invoke(app, ["render-overlay", str(tmp_path), "--executor-config", str(bad)])
    assert out.exit_code == 2 and str(bad) in out.output and "did you mean 'partition'" in out.output
    with pytest.raises(BadConfig, match="mem-per-cpu-gb"):
        ExecutorOptions(mem_per_cpu_gb=0)


def test_train_reads_its_config_from_yaml_flags_winning(tmp_path, monkeypatch):
    from skelwam_model.training.config import TrainConfig, TrainingMode

    built = []
    monkeypatch.setattr("skelpipe.stages.train.run_train", built.append)
    run = tmp_path / "run.yaml"
    run.write_text(f"robot: [{tmp_path / 'r'}]\nhuman: [{tmp_path / 'h'}]\nout: {tmp_path / 'o'}\nsteps: 300\n"
                   "ratio: [3, 1]\nencoders: {vae: tiny, latent_dtype: bfloat16}\n")
    out = runner.invoke(app, ["train", "--config", str(run), "--steps", "50", "--vae", str(tmp_path / "vae")])
    assert out.exit_code == 0, out.output
    (cfg,) = built
    assert cfg == TrainConfig(robot=(tmp_path / "r",), human=(tmp_path / "h",), out=tmp_path / "o", steps=50,
                              ratio=(3, 1), encoders={"vae": str(tmp_path / "vae"), "latent_dtype": "bfloat16"})
    assert cfg.mode is TrainingMode.COTRAIN                       # --human without --mode: cotrain
    run.write_text("robot: [r]\nout: o\nstpes: 3\n")
    out = runner.invoke(app, ["train", "--config", str(run)])
    assert out.exit_code == 2 and str(run) in out.output and "did you mean 'steps'" in out.output
    out = runner.invoke(app, ["train", "--robot", "r"])                  # no YAML: --out is still required
    assert out.exit_code == 2 and "out: missing required key" in out.output
