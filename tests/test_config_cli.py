"""The configs are the CLI (issue 22): a generated command has one option per config field, with
the field's help; the command line, YAML and Python build the same config through one
validation path, whose errors are one line naming the option."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from skelpipe.bench.configs import TransferConfig
from skelpipe.cli import COMMANDS, app
from skelpipe.commands import _nested_config
from skelpipe.config import cli_form
from skelpipe.errors import BadConfig
from skelpipe.execution.options import ExecutorOptions
from skelpipe.stages.configs import LiftHumanConfig, RenderOverlayConfig

runner = CliRunner()
#: argv of each command -> its config
CONFIGS = {(name,) if typer_app is app else ("bench", name): config for typer_app, name, config, _, _ in COMMANDS}


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_every_command_is_a_config():
    """Every command of the CLI (and of ``bench``) is generated from a config."""
    registered = {(c.name,) for c in app.registered_commands} | {
        ("bench", c.name) for g in app.registered_groups if g.name == "bench" for c in g.typer_instance.registered_commands}
    assert registered == set(CONFIGS)


def _fields(config, skip=()):
    """(field, info) of every command-line option of ``config``, nested configs flattened."""
    for field, info in (config.model_fields | config.cli_inputs).items():
        form = cli_form(info)
        if not form.get("cli") or field in skip:
            continue
        nested = _nested_config(info.annotation)
        if nested is not None:
            yield from _fields(nested, skip=tuple(form.get("shared", ())))
        else:
            yield field, info


@pytest.mark.parametrize("argv", sorted(CONFIGS), ids=" ".join)
def test_every_field_is_an_option_with_its_help(argv):
    shown = _flat(runner.invoke(app, [*argv, "--help"], terminal_width=400).output)
    for field, info in _fields(CONFIGS[argv]):
        form = cli_form(info)
        if not form.get("argument"):
            assert (form.get("flag") or "--" + field.replace("_", "-")) in shown, (argv, field)
        assert _flat(info.description) in shown, (argv, field)
    for nested in {_nested_config(i.annotation) for i in CONFIGS[argv].model_fields.values()} - {None}:
        if nested.config_flag:
            assert nested.config_flag in shown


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
    (["evaluate", "run", "-d", "d", "--episodes", "3-x"], "episodes: expected indices and ranges like 3,5-9"),
    (["bench", "transfer", "-o", "o", "--smoke", "--quick"], "give --smoke or --quick, not both"),
    (["bench", "transfer", "-o", "o", "--variants", "joint,nope"], "variants: unknown nope"),
    (["synth-world", "-o", "o", "--robot-variations", "workspace,left"], "variation: unknown 'left'"),
    (["config-schema", "nope"], "kind: one of embodiment, executor, train, transfer"),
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


def test_bench_transfer_reads_its_protocol_from_yaml(tmp_path, monkeypatch):
    """``--config`` holds any field (also those without a flag), ``--quick`` fills in the quick
    protocol under what is given, and flags win over the file."""
    built = []
    monkeypatch.setattr("skelpipe.bench.protocol.run_transfer", built.append)
    path = tmp_path / "transfer.yaml"
    path.write_text(f"out: {tmp_path / 'o'}\nmissing: [pad_moved, swapped]\nlr: 0.0005\nrollouts: 4\n")
    out = runner.invoke(app, ["bench", "transfer", "--config", str(path), "--quick", "--rollouts", "6",
                              "--variants", "joint,cotrain_rgb"])
    assert out.exit_code == 0, out.output
    (cfg,) = built
    assert cfg == TransferConfig.quick_config(tmp_path / "o", missing=("pad_moved", "swapped"), lr=5e-4, rollouts=6,
                                              variants=("joint", "cotrain_rgb"))
    assert (cfg.seeds, cfg.steps, cfg.rollouts) == (1, 6000, 6)
    assert TransferConfig.from_json(json.loads(json.dumps(cfg.to_json())), cfg.out) == cfg   # results.json round trip


def test_config_schema_prints_the_yaml_format_of_each_config():
    for kind, key in (("train", "steps"), ("transfer", "rollouts"), ("executor", "partition"),
                      ("embodiment", "arms")):
        out = runner.invoke(app, ["config-schema", kind])
        assert out.exit_code == 0, out.output
        schema = json.loads(out.output)
        assert key in schema["properties"], kind
    steps = json.loads(runner.invoke(app, ["config-schema", "train"]).output)["properties"]["steps"]
    assert "count" in steps["description"] and steps["default"] == 1000


def test_validate_exits_1_listing_each_violation(tmp_path):
    (tmp_path / "meta").mkdir()
    out = runner.invoke(app, ["validate", str(tmp_path)])
    assert out.exit_code == 1 and out.output.strip() and "valid LeRobot" not in out.output
