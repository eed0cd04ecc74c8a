"""``skelpipe bench transfer``: the human-to-robot transfer protocol on the synthetic world.

Steps (each writes its outputs under ``OUT`` and is skipped when they exist, so an interrupted run
resumes):

1. ``world/``: one ``synth-world`` generation: robot demos of the *seen* variations only (scenes
   over the whole workspace), human demos of every variation (seen and robot-missing).
2. ``heldout/``: robot demos of every variation from a fresh world seed (never trained on).
3. ``stats.json`` (the ``stats`` stage over both datasets) and ``vae/`` (``train-vae``): one of
   each for every run; ``probe.json``: is the block localisable in that VAE's latents.
4. ``runs/<variant>-s<seed>``: the ``train`` stage for every variant and seed with the same steps,
   stats, VAE and seeds, in ``workers`` parallel processes with one torch thread each.

Every stage runs in-process from its config (:func:`run_stage_job`: the same config the command
line would build, so the runs are those of ``skelpipe train ...``), its output in ``logs/``.
5. ``eval/<run>/open_loop.json``: the open-loop rows on every held-out demo (:mod:`.open_loop`:
   acting-hand keypoint, action, latent and goal errors beside the copy and mean-demo baselines).
6. ``rollouts/<policy>-s<seed>-<task>-<variation>.json``: closed-loop rollouts of every policy (the
   learned runs, their Action Experts on oracle keypoints, and the sanity rows: scripted oracle,
   wrong-goal oracle, trajectory replay, random actions) from the same randomised initial states.
7. ``results.json``, ``table.md``, ``transfer.png``: :mod:`.report`.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..progress import echo, progress_bar
from .clock import StepClock
from .configs import TransferConfig
from .report import write_report
from .rows import ORACLE_KP, SANITY, VARIANTS, has_keypoints, run_name

#: steps between training checkpoints (an interrupted protocol resumes its runs from them)
CHECKPOINT_EVERY = 1000


# ---- steps -------------------------------------------------------------------------------------

def run_stage_job(entry: str, cfg, log: str) -> None:
    """Run the stage entry point ``<module>:<function>`` of :mod:`skelpipe.stages` on its config
    ``cfg``, everything the process writes (its warnings, a library's messages) going to ``log``.
    One torch / OpenMP thread, as every parallel job of the protocol."""
    import importlib

    os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = "1"
    module, function = entry.split(":")
    run = getattr(importlib.import_module(f"skelpipe.stages.{module}"), function)
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(log, "w") as fh:
        os.dup2(fh.fileno(), 1)
        os.dup2(fh.fileno(), 2)
        try:
            run(cfg)
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def _stage_jobs(jobs: list[tuple[str, object, Path]], workers: int, label: str, quiet: bool) -> None:
    """Stage jobs (entry, config, log), ``workers`` spawned processes at a time (they die with this
    one), with a progress bar; the first user error stops them and is re-raised."""
    if not jobs:
        return
    from ..execution.pool import pool_map

    with progress_bar(quiet) as bar:
        task = bar.add_task(label, total=len(jobs))
        pool_map(run_stage_job, [(entry, c, str(log)) for entry, c, log in jobs], workers,
                 lambda i, _: bar.advance(task))


def generate_worlds(cfg: TransferConfig) -> tuple[Path, Path]:
    """The training world (robot: seen; human: every variation) and the held-out robot demos."""
    from .generate import SynthWorldConfig
    from .generate import run_synth_world as synth

    out = Path(cfg.out)
    common = dict(rig=cfg.rig, embodiment=cfg.embodiment, tasks=tuple(cfg.tasks), workers=cfg.workers, quiet=True)
    world, heldout = out / "world", out / "heldout"
    if not (world / "datasets" / "human" / "meta" / "info.json").is_file() or not _has_overlay(world / "datasets" / "robot"):
        synth(SynthWorldConfig(out=world, world_seed=cfg.world_seed, robot_variations=cfg.seen,
                               human_variations=cfg.variations, episodes=cfg.robot_episodes,
                               human_episodes=cfg.human_episodes, **common))
    if not _has_overlay(heldout / "datasets" / "robot"):
        synth(SynthWorldConfig(out=heldout, world_seed=heldout_seed(cfg), robot_variations=cfg.variations,
                               human_variations=cfg.seen, episodes=cfg.heldout_episodes, human_episodes=0, **common))
    return world, heldout


def heldout_seed(cfg: TransferConfig) -> int:
    """The held-out demos' world seed: fresh scenes, starts and IK restarts."""
    return cfg.world_seed + 1_000_003


def rollout_seed(cfg: TransferConfig) -> int:
    """The seed of the rollouts' initial states (shared by every policy and training seed)."""
    return cfg.world_seed + 2_000_003


def _has_overlay(dataset: Path) -> bool:
    info = dataset / "meta" / "info.json"
    return info.is_file() and "observation.images.overlay" in json.loads(info.read_text())["features"]


def shared_inputs(cfg: TransferConfig, world: Path) -> tuple[Path, Path]:
    """One keypoint statistics file and one trained tiny VAE for every run."""
    out = Path(cfg.out)
    robot, human = world / "datasets" / "robot", world / "datasets" / "human"
    from skelwam_model.training.vae_train import VAETrainConfig

    from ..stages.dataset_tools import StatsConfig

    stats = out / "stats.json"
    if not stats.is_file():
        _stage_jobs([("dataset_tools:compute_stats", StatsConfig((robot, human), stats), out / "logs" / "stats.log")],
                    1, "stats", cfg.quiet)
    vae = out / "vae"
    if not (vae / "vae.json").is_file():
        _stage_jobs([("train_vae:run_train_vae", VAETrainConfig((robot, human), vae, cfg.preset, steps=cfg.vae_steps,
                                                                 seed=cfg.world_seed, threads=1, quiet=True),
                      out / "logs" / "train-vae.log")], 1, "train-vae", cfg.quiet)
    return stats, vae


def encode_caches(cfg: TransferConfig, world: Path, vae: Path) -> None:
    """The latent caches of every condition the variants use, filled once."""
    out = Path(cfg.out)
    robot, human = world / "datasets" / "robot", world / "datasets" / "human"
    conditions = sorted({VARIANTS[v].condition for v in cfg.variants}, key=lambda c: c not in ("skeleton", "overlay"))
    videos = {"overlay" if c in ("skeleton", "overlay") else "rgb": c for c in conditions}
    marker = out / "logs" / "encoded.json"
    if marker.is_file() and json.loads(marker.read_text()) == sorted(videos):
        return
    from ..stages.configs import EncodeConfig

    jobs = [("encode:run_encode", EncodeConfig((robot, human, out / "heldout" / "datasets" / "robot"), preset=cfg.preset,
                                               vae=str(vae), condition=c, quiet=True), out / "logs" / f"encode-{v}.log")
            for v, c in videos.items()]
    _stage_jobs(jobs, cfg.workers, "encode", cfg.quiet)
    marker.write_text(json.dumps(sorted(videos)) + "\n")


def run_dir(cfg: TransferConfig, variant: str, seed: int) -> Path:
    return Path(cfg.out) / "runs" / run_name(variant, seed)


def train_runs(cfg: TransferConfig, world: Path, stats: Path, vae: Path) -> None:
    """Every variant x seed, ``workers`` at a time (finished runs are skipped, partial ones resume)."""
    from skelwam_model.data.cache import EncoderSpec
    from skelwam_model.training.train import TrainConfig

    jobs = []
    for variant in cfg.variants:                 # variant-major: a variant's seeds finish together
        for seed in range(cfg.seeds):
            run = run_dir(cfg, variant, seed)
            if (run / "model.safetensors").is_file():
                continue
            mode, condition, ratio = VARIANTS[variant]
            resume = (run / "checkpoints" / "latest").is_file()
            if not resume and run.exists():       # interrupted before its first checkpoint: start over
                shutil.rmtree(run)
            train = TrainConfig(robot=(world / "datasets" / "robot",), out=run, preset=cfg.preset, mode=mode,
                                human=(world / "datasets" / "human",) if mode == "cotrain" else (),
                                steps=cfg.steps, action_steps=cfg.action_steps if mode == "cotrain" else None,
                                ratio=ratio, batch_size=cfg.batch_size, lr=cfg.lr, seed=seed, stats=stats,
                                encoders=EncoderSpec(str(vae)), condition=condition, threads=1,
                                checkpoint_every=CHECKPOINT_EVERY, resume=resume, quiet=True)
            jobs.append(("train:run_train", train, Path(cfg.out) / "logs" / f"train-{variant}-s{seed}.log"))
    _stage_jobs(jobs, cfg.workers, "train", cfg.quiet)


def heldout_episodes(heldout_dataset: Path) -> dict[tuple[str, str], list[int]]:
    """(task, variation) -> episode indices of the held-out robot dataset (from the episode keys
    ``<task>-<variation>-<index>``)."""
    meta = json.loads((heldout_dataset / "meta" / "skelpipe.json").read_text())
    out: dict[tuple[str, str], list[int]] = {}
    for e in meta["episodes"]:
        task, variation, _ = e["key"].split("-")
        out.setdefault((task, variation), []).append(int(e["episode_index"]))
    return out


def open_loop_path(cfg: TransferConfig, run: str) -> Path:
    return Path(cfg.out) / "eval" / run / "open_loop.json"


def run_open_loop_job(cfg: TransferConfig, run: str, seed: int) -> None:
    """One run's open-loop rows on every held-out demo (:func:`open_loop.run_open_loop`)."""
    import torch

    from .open_loop import run_open_loop

    torch.set_num_threads(1)
    robot, rig, _ = world_objects(cfg, world_settings(cfg)[0])
    out = Path(cfg.out)
    run_open_loop(out / "runs" / run, out / "heldout", out / "world" / "datasets" / "robot", rig, robot.acting,
                  seed, open_loop_path(cfg, run))


def open_loop(cfg: TransferConfig) -> None:
    """Every run's open-loop rows, ``workers`` processes (finished runs are skipped). Anchor noise
    is seeded per (seed, episode, anchor), so an episode's numbers do not depend on the others."""
    todo = [(run_dir(cfg, v, s).name, s) for s in range(cfg.seeds) for v in cfg.variants
            if not open_loop_path(cfg, run_dir(cfg, v, s).name).is_file()]
    _pool(run_open_loop_job, [(cfg, run, seed) for run, seed in todo], cfg.workers, "open loop", cfg.quiet)


def probe(cfg: TransferConfig) -> None:
    """``probe.json``: the block-position probe of the benchmark's VAE (:mod:`.probe`)."""
    path = Path(cfg.out) / "probe.json"
    if cfg.probe_scenes <= 0 or path.is_file():
        return
    _pool(run_probe_job, [(cfg,)], 1, "probe", cfg.quiet)


def run_probe_job(cfg: TransferConfig) -> None:
    import torch

    from ..dataset.files import atomic_write_text
    from .probe import probe_block_position

    torch.set_num_threads(1)
    fps, overlay_size = world_settings(cfg)
    _, rig, _ = world_objects(cfg, fps)
    result = probe_block_position(Path(cfg.out) / "vae", cfg.preset, cfg.embodiment, rig, overlay_size,
                                  scenes=cfg.probe_scenes)
    atomic_write_text(Path(cfg.out) / "probe.json", json.dumps(result, indent=1) + "\n")


def _pool(fn, arg_tuples: list[tuple], workers: int, label: str, quiet: bool) -> None:
    """``fn(*args)`` for every tuple, ``workers`` spawned processes (never forked from a process
    that may hold torch's threads), with a progress bar."""
    if not arg_tuples:
        return
    import multiprocessing as mp

    with progress_bar(quiet) as bar, ProcessPoolExecutor(max(1, min(workers, len(arg_tuples))),
                                                         mp_context=mp.get_context("spawn")) as pool:
        task = bar.add_task(label, total=len(arg_tuples))
        for _ in pool.map(fn, *zip(*arg_tuples)):
            bar.advance(task)


# ---- closed loop -------------------------------------------------------------------------------

@dataclass(frozen=True)
class RolloutJob:
    """One policy x seed x task x variation: ``rollouts`` episodes from the shared initial states."""

    policy: str            # a variant name or one of SANITY
    seed: int
    task: str
    variation: str
    out: Path

    @property
    def path(self) -> Path:
        return self.out / "rollouts" / f"{self.policy}-s{self.seed}-{self.task}-{self.variation}.json"


_WORKER: dict = {}


def world_objects(cfg: TransferConfig, fps: int = 10):
    """Per-process world objects (URDF parsing is slow): robot, rig, planner at ``fps``."""
    if "robot" not in _WORKER:
        import torch

        from ..robot.embodiment import load_embodiment
        from .robot import WorldRobot
        from .script import Planner
        from .world import WorldConfig, default_rig, load_rig

        torch.set_num_threads(1)
        robot = WorldRobot(load_embodiment(cfg.embodiment), ik_seed=cfg.world_seed)
        _WORKER.update(robot=robot, rig=load_rig(cfg.rig) if cfg.rig else default_rig(),
                       planner=Planner(robot.hand, WorldConfig().block_size, fps))
    return _WORKER["robot"], _WORKER["rig"], _WORKER["planner"]


def validation_seed(cfg: TransferConfig) -> int:
    """The seed of the validation initial states: settings (e.g. the execution horizon) are chosen
    on them, never on the benchmark's own rollout states."""
    return cfg.world_seed + 3_000_017


def rollout_states(cfg: TransferConfig, task: str, variation: str, i: int, planner, validation: bool = False):
    """The i-th initial state of (task, variation): (scene, start hand pose (4, 4)), the same for
    every policy and seed; ``validation``: from the validation states instead."""
    from .rollout import start_pose
    from .world import WorldConfig, episode_rng, sample_scene

    key = f"{task}-{variation}-{i:03d}"
    base = validation_seed(cfg) if validation else rollout_seed(cfg)
    scene = sample_scene(task, variation, episode_rng(base, "rollout-scene", key), WorldConfig())
    return scene, start_pose(planner, scene, episode_rng(base, "rollout-start", key))


def replay_trajectories(world_dataset: Path) -> list[np.ndarray]:
    """The recorded action column of every robot training demo (T, D)."""
    from ..dataset.reader import DatasetReader

    reader = DatasetReader(world_dataset)
    return [np.asarray(reader.column(e, "action"), np.float32) for e in range(reader.num_episodes)]


def make_policy(cfg: TransferConfig, name: str, seed: int, index: int, env, planner, demos):
    """The policy ``name`` (a variant, ``<variant>_oracle_kp`` or one of SANITY) for rollout
    ``index`` of training seed ``seed``."""
    from .learned_policy import RunPolicy
    from .rollout import OraclePolicy, RandomPolicy, ReplayPolicy, WrongGoalPolicy

    if name == "oracle":
        return OraclePolicy(env, planner)
    if name == "wrong_goal":
        return WrongGoalPolicy(env, planner)
    if name == "replay":
        return ReplayPolicy(demos[(index + seed) % len(demos)])
    if name == "random":
        return RandomPolicy(env, seed=seed)
    if name.endswith(ORACLE_KP):
        return RunPolicy(run_dir(cfg, name[:-len(ORACLE_KP)], seed), env, seed=seed, execute_s=cfg.execute_s,
                         oracle_keypoints=planner)
    return RunPolicy(run_dir(cfg, name, seed), env, seed=seed, execute_s=cfg.execute_s)


def world_settings(cfg: TransferConfig) -> tuple[int, int]:
    """(fps, overlay size px) of the generated world."""
    world = json.loads((Path(cfg.out) / "world" / "world.json").read_text())["config"]
    return int(world["fps"]), int(world["overlay_size"])


def run_rollout_job(cfg: TransferConfig, job: RolloutJob, validation: bool = False) -> dict:
    """All rollouts of one job (on the validation states if ``validation``); writes ``job.path``
    atomically and returns its record."""
    from .generate import INSTRUCTIONS
    from .learned_policy import RunPolicy
    from .rollout import RobotWorldEnv, rollout

    fps, overlay_size = world_settings(cfg)
    robot, rig, planner = world_objects(cfg, fps)
    demos = replay_trajectories(Path(cfg.out) / "world" / "datasets" / "robot") if job.policy == "replay" else None
    records, learned = [], None
    t0 = time.perf_counter()
    for i in range(cfg.rollouts):
        scene, start = rollout_states(cfg, job.task, job.variation, i, planner, validation)
        env = RobotWorldEnv(robot, rig, scene, INSTRUCTIONS[job.task], fps=fps, overlay_size=overlay_size)
        plan_len = len(planner.plan(scene, start).poses)
        max_steps = int(np.ceil(cfg.time_limit * plan_len))
        if learned is not None:                        # a run is loaded once per job
            learned.env = env
        policy = learned or make_policy(cfg, job.policy, job.seed, i, env, planner, demos)
        learned = policy if isinstance(policy, RunPolicy) else None
        episode_seed = i
        res = rollout(env, policy, start, max_steps=max_steps, seed=episode_seed)
        extra = {}
        if isinstance(policy, RunPolicy) and policy.predicted:
            extra = prediction_reach(policy, robot, rig, scene)
        records.append({"index": i, "episode_seed": episode_seed, "success": bool(res.success),
                        "psr": res.psr(job.task), "stages": {k: bool(v) for k, v in res.stages.items()},
                        "steps": int(res.steps), "max_steps": max_steps,
                        "collided": bool(env.sim_state.collided), "held_at_end": bool(env.sim_state.held),
                        "block_start_xyz": [float(x) for x in scene.block.centre],
                        "block_final_xyz": [float(x) for x in env.sim_state.block.centre],
                        **approach(robot, res.states, scene), **extra,
                        "actions_sha": actions_digest(res.actions)})
    record = {"policy": job.policy, "seed": job.seed, "variation": job.variation, "task": job.task,
              "seconds": time.perf_counter() - t0, "rollouts": records}
    job.path.parent.mkdir(parents=True, exist_ok=True)
    tmp = job.path.with_name(job.path.name + ".partial")
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    tmp.rename(job.path)
    return record


def approach(robot, states: np.ndarray, scene) -> dict:
    """Where the hand went: the closest the hand root came (in x, y, metres) to the block and to
    the block the robot demos would pick (:func:`world.robot_goal_scene`)."""
    from .world import robot_goal_scene

    xy = robot.acting_pose(states)[:, :2, 3]
    block = np.asarray(scene.block.centre[:2])
    demo_block = np.asarray(robot_goal_scene(scene).block.centre[:2])
    return {"closest_to_block_m": float(np.linalg.norm(xy - block, axis=1).min()),
            "closest_to_demo_block_m": float(np.linalg.norm(xy - demo_block, axis=1).min())}


def prediction_reach(policy, robot, rig, scene) -> dict:
    """A per-rollout diagnostic (the open-loop goal error is the metric): over every sampled chunk's
    predicted frames 1..T-1 (frame 0 is the observation, re-imposed), the closest the predicted
    grasp centre comes to the block and to the robot demos' block, in metres (3-D, base frame)."""
    from ..skeleton import HANDS
    from .open_loop import grasp_points
    from .world import robot_goal_scene

    block = np.asarray(scene.block.centre, float)
    demo_block = np.asarray(robot_goal_scene(scene).block.centre, float)
    hand = HANDS.index(robot.acting)
    points = np.concatenate([grasp_points(kp[1:, hand], rig) for _, kp in policy.predicted])  # (calls*(T-1), 3)
    return {"predicted_closest_to_block_m": float(np.linalg.norm(points - block, axis=1).min()),
            "predicted_closest_to_demo_block_m": float(np.linalg.norm(points - demo_block, axis=1).min())}


def actions_digest(a: np.ndarray) -> str:
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(a, np.float32).tobytes()).hexdigest()[:16]


def closed_loop(cfg: TransferConfig) -> None:
    """Every (policy, seed, task, variation) job, ``workers`` processes (finished jobs are skipped)."""
    jobs = [RolloutJob(p, s, t, v, Path(cfg.out)) for s in range(cfg.seeds) for p in cfg.policies
            for t in cfg.tasks for v in cfg.variations]
    todo = [j for j in jobs if not j.path.is_file()]
    _pool(run_rollout_job, [(cfg, j) for j in todo], cfg.workers, "rollouts", cfg.quiet)


def run_transfer(cfg: TransferConfig) -> dict:
    """The whole protocol; returns the results record (also ``OUT/results.json``)."""
    from ..robot.embodiment import load_embodiment
    from .world import load_rig

    if cfg.rig is not None:                   # bad inputs fail before anything is written
        load_rig(cfg.rig)
    load_embodiment(cfg.embodiment)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    clock = StepClock(out / "logs" / "timings.json")      # summed over resumed invocations
    with clock.step("world"):
        world, _ = generate_worlds(cfg)
    with clock.step("stats_vae"):
        stats, vae = shared_inputs(cfg, world)
    with clock.step("encode"):
        encode_caches(cfg, world, vae)
    with clock.step("probe"):
        probe(cfg)
    with clock.step("train"):
        train_runs(cfg, world, stats, vae)
    with clock.step("open_loop"):
        open_loop(cfg)
    with clock.step("rollouts"):
        closed_loop(cfg)
    timings = clock.report()
    results = write_report(cfg, timings, invocations=clock.invocations)
    echo(f"{out}: results.json, table.md, transfer.png ({timings['total']:.0f} s over {clock.invocations} "
         f"invocation(s))", cfg.quiet)
    return results


__all__ = ["TransferConfig", "VARIANTS", "SANITY", "ORACLE_KP", "run_transfer", "run_rollout_job", "RolloutJob",
           "rollout_states", "validation_seed", "has_keypoints"]
