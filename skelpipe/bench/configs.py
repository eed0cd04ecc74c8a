"""The transfer benchmark's configs: ``synth-world``, ``bench transfer`` and ``bench view-rollout``
(frozen pydantic models whose fields are the command line, :mod:`skelpipe.config`). Light: the
command line is built from them without importing the world's simulation."""

from __future__ import annotations

from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any, ClassVar

from pydantic import field_validator, model_validator

from ..config import QUIET_HELP, StageConfig, comma_names, option
from .rows import DEFAULT_VARIANTS, NO_HUMAN, VARIANTS
from .world import TASKS, VARIATIONS, WorldConfig, check_names

#: seconds of each sampled action chunk a learned policy executes before the next observation;
#: chosen on robot-only runs and validation initial states by benchmarks/horizon.py
#: (docs/benchmarks.md, Execution horizon)
EXECUTE_S = 2.0
RIG_HELP = ("Rig file: image size, intrinsics (px) and T_base_camera (docs/benchmark-transfer.md); default: the "
            "bundled front camera.")


@dataclass(frozen=True)
class EstimatorNoise:
    """The simulated hand estimator's errors. pixel_px: std of the 2-D noise (px). scale: range
    of the per-clip scale error of the relative joints (factor). rotation_deg: range of the
    per-frame rotation error (degrees)."""

    pixel_px: float = 1.0
    scale: tuple[float, float] = (0.9, 1.1)
    rotation_deg: tuple[float, float] = (2.0, 5.0)


def _json(value: Any) -> Any:
    return asdict(value) if is_dataclass(value) else str(value) if isinstance(value, Path) else value


class SynthWorldConfig(StageConfig):
    """Options of ``skelpipe synth-world`` (units in each field's help). noise: the simulated hand
    estimator's errors; world: block, pad and jitter sizes; datasets: also run ingest-robot /
    lift-human / render-overlay (``--no-datasets``: False)."""

    cli_inputs: ClassVar[dict[str, Any]] = {
        "no_datasets": option(False, "Only write the bags and clips, skip ingest-robot / lift-human / render-overlay.",
                              cli_type="bool"),
    }

    out: Path = option(help="Output folder: rig.yaml, world.json, raw/ bags and clips, datasets/robot and "
                            "datasets/human.", short="-o")
    rig: Path | None = option(None, RIG_HELP)
    embodiment: str = option("fr3_xhand", "Bundled config or YAML path; its right arm acts.", short="-e")
    world_seed: int = option(0, "Seed of every random choice (scenes, starts, noise).")
    tasks: tuple[str, ...] = option(("pick_place",), "reach_grasp or pick_place (repeatable).",
                                    flag="--task", cli_type="strs")
    robot_variations: tuple[str, ...] = option(("workspace",), "Comma-separated variations the robot demos cover "
                                               f"({', '.join(VARIATIONS)}: docs/benchmark-transfer.md).",
                                               cli_type="str")
    human_variations: tuple[str, ...] = option(tuple(VARIATIONS), "Comma-separated variations the human demos cover.",
                                               cli_type="str")
    episodes: int = option(4, "Robot demos per task and robot variation (count).", ge=0)
    human_episodes: int | None = option(None, "Human demos per task and human variation (default: --episodes).", ge=0)
    fps: int = option(10, "Control and camera rate (frames/s).", cli=False, ge=1)
    hand_size_m: float = option(0.18, "Human hand length in metres (bone chain wrist -> middle tip).",
                                flag="--hand-size", ge=0.10, le=0.30)
    noise: EstimatorNoise = option(EstimatorNoise(), "The simulated estimator's errors.", cli=False)
    world: WorldConfig = option(WorldConfig(), "Block, pad and jitter sizes.", cli=False)
    overlay_size: int = option(384, "render-overlay size (px; 0 = skip).", cli=False, ge=0)
    datasets: bool = option(True, "Also build the datasets through the real stages.", cli=False)
    workers: int | None = option(1, "Episodes processed in parallel by the stages (processes).", short="-j", ge=1)
    quiet: bool = option(False, QUIET_HELP, short="-q")

    _names = field_validator("robot_variations", "human_variations", mode="before")(comma_names)

    @model_validator(mode="before")
    @classmethod
    def _no_datasets(cls, values: Any) -> Any:
        if isinstance(values, dict) and "no_datasets" in values:
            values = dict(values)
            values["datasets"] = not values.pop("no_datasets")
        return values

    @model_validator(mode="after")
    def _known(self) -> SynthWorldConfig:
        check_names(self.tasks, self.robot_variations + self.human_variations)
        return self

    def to_json(self) -> dict:
        """What ``world.json`` records (not where or how it ran: the same world written elsewhere
        gives the same bytes)."""
        return {k: _json(v) for k, v in self if k not in ("out", "quiet", "workers")}


#: ``bench transfer --smoke``: one task, the workspace and one task-level missing variation, tiny
#: steps, 1 seed, two variants: the machinery, not a result
SMOKE = dict(seeds=1, tasks=("pick_place",), seen=("workspace",), missing=("pad_moved",), robot_episodes=2,
             human_episodes=1, heldout_episodes=1, preset="tiny", vae_steps=20, steps=20, batch_size=4, rollouts=2,
             variants=("joint", "cotrain"), probe_scenes=16)
#: ``bench transfer --quick`` (docs/benchmarks.md gives its wall time): one seed, robot only and
#: cotrain, half the robot demos and training steps, fewer human and held-out demos
QUICK = dict(seeds=1, robot_episodes=24, human_episodes=4, heldout_episodes=2, steps=6000,
             variants=("joint", "cotrain"), probe_scenes=200)


class TransferConfig(StageConfig):
    """Options of ``skelpipe bench transfer`` (units in each field's help; ``--config FILE.yaml``
    holds any of them, flags winning). missing variations in ``world.EXTRAPOLATION`` are reported
    apart; tasks: several train one multi-task model per run, told apart by the instruction."""

    config_flag: ClassVar[str | None] = "--config"
    config_name: ClassVar[str] = "transfer"
    config_help: ClassVar[str] = "benchmark options (keys: the field names, e.g. seeds, steps, rollouts)"
    on_interrupt: ClassVar[str] = "finished steps, runs and rollouts are kept; a rerun resumes (a run from its last checkpoint)"
    cli_inputs: ClassVar[dict[str, Any]] = {
        "quick": option(False, "The shorter protocol: 1 seed, robot only and cotrain, fewer demos and steps "
                               "(docs/benchmark-transfer.md).", cli_type="bool"),
    }

    out: Path = option(help="Output folder: world/, heldout/, stats.json, vae/, probe.json, runs/, eval/, rollouts/, "
                            "results.json, table.md, transfer.png.", short="-o")
    seeds: int = option(3, "Training and sampling seeds per variant (count).", ge=1)
    rig: Path | None = option(None, "Rig file (as synth-world); default: the bundled camera framing the workspace.")
    embodiment: str = option("fr3_xhand_right", "Bundled config or YAML path; its right arm acts (default: one FR3 + "
                                                "XHand).", short="-e")
    world_seed: int = option(0, "Seed of the world (held-out demos and rollout starts derive from it).")
    tasks: tuple[str, ...] = option(("pick_place",), f"{' or '.join(reversed(TASKS))}; repeat it to train one "
                                    "multi-task model per run over several.", flag="--task",
                                    cli_type="strs")
    seen: tuple[str, ...] = option(("workspace",), "Comma-separated variations the robot demos cover.", cli_type="str")
    missing: tuple[str, ...] = option(("pad_moved", "platform", "swapped", "beyond"), "Comma-separated robot-missing "
                                      "variations, human demos and evaluation only (beyond is reported as "
                                      "extrapolation).", cli_type="str")
    robot_episodes: int = option(48, "Robot demos per task and seen variation (count).", ge=1)
    human_episodes: int = option(8, "Human demos per task and variation (count).", ge=1)
    heldout_episodes: int = option(4, "Held-out robot demos per task and variation (count).", cli=False, ge=1)
    preset: str = option("tiny128", "Model preset of every run (tiny128: 128 px frames, 8x8 latents).")
    vae_steps: int = option(400, "train-vae steps (count).", cli=False, ge=1)
    steps: int = option(12000, "Training steps of every run, and of the cotrained Action Expert's stage (count).", ge=1)
    action_steps: int | None = option(None, "Steps of cotrain's Action-Expert stage (count; default: steps).",
                                      cli=False, ge=1)
    batch_size: int = option(8, "Clips per training step.", cli=False, ge=1)
    lr: float = option(1e-3, "Peak learning rate.", cli=False, gt=0)
    rollouts: int = option(16, "Closed-loop rollouts per task, variation, policy and seed (count).", ge=1)
    time_limit: float = option(1.5, "Rollout length as a multiple of the scripted demo's.", cli=False, gt=0)
    execute_s: float = option(EXECUTE_S, "Seconds executed per sampled action chunk.", cli=False, gt=0)
    variants: tuple[str, ...] = option(DEFAULT_VARIANTS, f"Comma-separated subset of {','.join(VARIANTS)} "
                                       f"({NO_HUMAN}: a diagnostic row, docs/benchmark-transfer.md).",
                                       cli_type="str")
    oracle_keypoints: bool = option(True, "Also roll out every keypoint variant's Action Expert on the scripted "
                                          "plan's keypoints.", cli=False)
    probe_scenes: int = option(600, "Scenes of the block-position probe (0: none).", cli=False, ge=0)
    workers: int = option(2, "Parallel processes, one torch thread each.", short="-j", ge=1)
    smoke: bool = option(False, "The machinery only: the workspace and pad_moved, tiny steps, 1 seed, robot only and "
                                "cotrain.")
    quiet: bool = option(False, QUIET_HELP, short="-q")

    _names = field_validator("seen", "missing", "variants", mode="before")(comma_names)

    @model_validator(mode="before")
    @classmethod
    def _protocol(cls, values: Any) -> Any:
        """``smoke`` / ``quick``: their protocol's values under the ones given."""
        if not isinstance(values, dict):
            return values
        values = dict(values)
        quick = values.pop("quick", False)
        if quick and values.get("smoke"):
            raise ValueError("give --smoke or --quick, not both")
        return (SMOKE if values.get("smoke") else QUICK if quick else {}) | values

    @model_validator(mode="after")
    def _known(self) -> TransferConfig:
        if not self.tasks:
            raise ValueError(f"task: choose at least one of {', '.join(TASKS)}")
        check_names(self.tasks, self.seen + self.missing)
        if set(self.seen) & set(self.missing):
            raise ValueError("seen and missing variations overlap")
        unknown = [v for v in self.variants if v not in VARIANTS]
        if unknown:
            raise ValueError(f"variants: unknown {', '.join(unknown)}; choose from {', '.join(VARIANTS)}")
        return self

    @staticmethod
    def smoke_config(out: Path, **kw: Any) -> TransferConfig:
        return TransferConfig(out=out, smoke=True, **kw)

    @staticmethod
    def quick_config(out: Path, **kw: Any) -> TransferConfig:
        return TransferConfig(out=out, quick=True, **kw)

    @property
    def policies(self) -> tuple[str, ...]:
        """Every row: the sanity policies, the variants, and the oracle-keypoint rows."""
        from .rows import ORACLE_KP, SANITY, has_keypoints

        okp = tuple(v + ORACLE_KP for v in self.variants if self.oracle_keypoints and has_keypoints(v))
        return tuple(SANITY) + tuple(self.variants) + okp

    @property
    def variations(self) -> tuple[str, ...]:
        return tuple(self.seen) + tuple(self.missing)

    @staticmethod
    def from_json(saved: dict, out: Path) -> TransferConfig:
        """The config stored in ``results.json`` (:meth:`to_json`), for the folder ``out``."""
        known = {k: v for k, v in saved.items() if k in TransferConfig.model_fields}
        if "task" in saved and "tasks" not in saved:           # results.json of a one-task protocol
            known["tasks"] = (saved["task"],)
        return TransferConfig(**{**known, "out": Path(out)})

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else _json(v) for k, v in self if k != "quiet"}


class ViewRolloutConfig(StageConfig):
    """Options of ``skelpipe bench view-rollout``."""

    out: Path = option(help="A `skelpipe bench transfer` output folder.", argument=True)
    policy: str = option("cotrain", "A variant (joint, cotrain, ...), <variant>_oracle_kp, or oracle / wrong_goal / "
                                    "replay / random.")
    seed: int = option(0, "Training seed of the run.")
    task: str | None = option(None, "The task (default: the protocol's first).")
    variation: str = option("pad_moved", "The variation (e.g. a robot-missing one).")
    index: int = option(0, "Rollout index (initial state) within the variation.", ge=0)
    rrd: Path | None = option(None, "Output .rrd (default OUT/rrd/<policy>-s<seed>-<task>-<variation>-<index>.rrd).",
                              short="-o")


__all__ = ["EXECUTE_S", "EstimatorNoise", "QUICK", "SMOKE", "SynthWorldConfig", "TransferConfig", "ViewRolloutConfig"]
