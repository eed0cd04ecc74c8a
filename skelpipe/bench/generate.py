"""``skelpipe synth-world``: robot bags, human clips + detections, and through the real stages the
robot and human datasets with overlays.

Layout of ``OUT``::

    rig.yaml                      the camera (intrinsics + T_base_camera), input to every run
    world.json                    config, and per episode: scene, success, stages, IK report
    raw/bags/<key>/<key>.mcap     robot demos (ROS 2 MCAP)
    raw/human/<key>.mp4           human demos, + <key>.detections.json, <key>.truth.npz
    raw/human/camera.yaml         the rig camera as a calibration file for lift-human
    datasets/robot, datasets/human   ingest-robot / lift-human outputs, with overlays

Episode keys are ``<task>-<variation>-<index>``. An episode's scene and noise come from
``episode_rng(world_seed, kind, key)`` only, so any subset regenerates identically. Finished
bags / clips are skipped on a rerun (each is written under a temporary name and renamed).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..progress import echo, progress_bar
from ..robot.embodiment import load_embodiment
from .configs import SynthWorldConfig
from .hands import HumanHand
from .human_demo import plan_human_demo, write_calibration, write_human_clip
from .robot import WorldRobot
from .robot_demo import plan_robot_demo, write_robot_bag
from .script import Planner
from .world import default_rig, episode_rng, load_rig, sample_scene, save_rig

#: the language instruction of each task
INSTRUCTIONS = {"reach_grasp": "pick up the red block", "pick_place": "put the red block on the blue pad"}


@dataclass
class SynthWorldResult:
    """out: the folder. robot_bags / human_clips: written inputs. robot_dataset / human_dataset:
    dataset folders (None when not built). timings_s: seconds per phase."""

    out: Path
    robot_bags: list[Path]
    human_clips: list[Path]
    robot_dataset: Path | None
    human_dataset: Path | None
    timings_s: dict[str, float]


def episode_keys(tasks, variations, count: int) -> list[tuple[str, str, str]]:
    """[(task, variation, key)] in generation order."""
    return [(t, v, f"{t}-{v}-{i:03d}") for t in tasks for v in variations for i in range(count)]


def run_synth_world(cfg: SynthWorldConfig) -> SynthWorldResult:
    """Generate the world's demos and (``cfg.datasets``) the datasets through the real stages."""
    out = Path(cfg.out)
    rig = load_rig(cfg.rig) if cfg.rig else default_rig()  # bad inputs fail before anything is written
    emb = load_embodiment(cfg.embodiment)
    (out / "raw" / "bags").mkdir(parents=True, exist_ok=True)
    (out / "raw" / "human").mkdir(parents=True, exist_ok=True)
    save_rig(rig, out / "rig.yaml")
    robot = WorldRobot(emb, ik_seed=cfg.world_seed)
    robot_planner = Planner(robot.hand, cfg.world.block_size, cfg.fps)
    human_planner = Planner(HumanHand(cfg.hand_size_m), cfg.world.block_size, cfg.fps)
    timings: dict[str, float] = {}
    record: dict = {"config": json.loads(json.dumps(cfg.to_json(), default=float)), "rig": rig.to_yaml(), "robot": {}, "human": {}}

    robot_jobs = episode_keys(cfg.tasks, cfg.robot_variations, cfg.episodes)
    n_human = cfg.episodes if cfg.human_episodes is None else cfg.human_episodes
    human_jobs = episode_keys(cfg.tasks, cfg.human_variations, n_human)
    bags, clips = [], []
    t0 = time.perf_counter()
    with progress_bar(cfg.quiet) as bar:
        task_id = bar.add_task("synth-world robot", total=len(robot_jobs))
        for task, var, key in robot_jobs:
            scene = sample_scene(task, var, episode_rng(cfg.world_seed, "robot-scene", key), cfg.world)
            demo = plan_robot_demo(robot, robot_planner, scene, episode_rng(cfg.world_seed, "robot-start", key))
            folder = out / "raw" / "bags" / key
            bag = folder / f"{key}.mcap"
            if not bag.is_file():
                write_robot_bag(folder, robot, rig, demo, cfg.fps)
            bags.append(bag)
            record["robot"][key] = {"task": task, "variation": var, "scene": _scene_json(scene),
                                    "success": demo.trace.success, "stages": demo.trace.stages,
                                    "frames": len(demo.rows), "ik_reached": demo.ik_reached,
                                    "ik_max_pos_err_m": demo.ik_max_pos_err_m,
                                    "ik_max_rot_err_rad": demo.ik_max_rot_err_rad,
                                    "events": plan_events(demo.trace.plan)}
            bar.advance(task_id)
        timings["robot_demos"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        task_id = bar.add_task("synth-world human", total=len(human_jobs))
        for task, var, key in human_jobs:
            scene = sample_scene(task, var, episode_rng(cfg.world_seed, "human-scene", key), cfg.world)
            trace = plan_human_demo(human_planner, scene, episode_rng(cfg.world_seed, "human-start", key))
            clip = out / "raw" / "human" / f"{key}.mp4"
            if not clip.is_file():
                write_human_clip(clip.parent, key, rig, trace, cfg.hand_size_m, cfg.fps, cfg.noise,
                                 episode_rng(cfg.world_seed, "human-noise", key))
            clips.append(clip)
            record["human"][key] = {"task": task, "variation": var, "scene": _scene_json(scene),
                                    "success": trace.success, "stages": trace.stages, "frames": len(trace.blocks)}
            bar.advance(task_id)
        timings["human_demos"] = time.perf_counter() - t0
    calibration = write_calibration(out / "raw" / "human" / "camera.yaml", rig.intrinsics)
    failed = [k for part in ("robot", "human") for k, v in record[part].items() if not v["success"]]
    if failed:
        echo(f"warning: scripted demos that do not reach success: {', '.join(failed)}", cfg.quiet)
    _write_json(out / "world.json", record)

    robot_ds = human_ds = None
    if cfg.datasets:
        robot_ds, human_ds = _build_datasets(cfg, out, bags, clips, calibration, timings)
    echo(f"{out}: {len(bags)} robot demos, {len(clips)} human demos "
         f"({', '.join(f'{k} {v:.1f} s' for k, v in timings.items())})", cfg.quiet)
    return SynthWorldResult(out, bags, clips, robot_ds, human_ds, timings)


def plan_events(plan) -> dict[str, int]:
    """Frame indices of a scripted plan's goal moments: ``grasp`` (the last frame of the close
    phase: the hand closed on the block, its grasp point at the block's centre) and, for
    pick_place, ``place`` (the last frame of the place phase: the block at its place pose just
    before release)."""
    phases = np.asarray(plan.phase)
    events = {"grasp": int(np.flatnonzero(phases == "close")[-1])}
    if (phases == "place").any():
        events["place"] = int(np.flatnonzero(phases == "place")[-1])
    return events


def _build_datasets(cfg, out, bags, clips, calibration, timings):
    """ingest-robot and lift-human per task (one instruction each), then render-overlay."""
    from ..human.lift import LiftSettings
    from ..stages import ingest_robot, lift_human, render_overlay

    robot_ds, human_ds = out / "datasets" / "robot", out / "datasets" / "human"
    t0 = time.perf_counter()
    for task in cfg.tasks:
        mine = [b for b in bags if b.parent.name.startswith(f"{task}-")]
        if mine:
            ingest_robot.run_ingest_robot(ingest_robot.IngestRobotConfig(bags=tuple(mine), embodiment=cfg.embodiment, out=robot_ds,
                                                            task=INSTRUCTIONS[task], workers=cfg.workers, quiet=True))
    timings["ingest_robot"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    size = lift_human.HandSize(cfg.hand_size_m, cfg.hand_size_m)
    for task in cfg.tasks:
        mine = [c for c in clips if c.name.startswith(f"{task}-")]
        if mine:
            lift_human.run_lift_human(lift_human.LiftHumanConfig(clips=tuple(mine), out=human_ds, hand_size=size,
                                                      intrinsics=calibration, estimator="replay",
                                                      task=INSTRUCTIONS[task], workers=cfg.workers,
                                                      lift=LiftSettings(), quiet=True))
    timings["lift_human"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    built = [d for d in (robot_ds, human_ds) if d.is_dir()]
    if cfg.overlay_size:
        for d in built:
            render_overlay.run_render_overlay(render_overlay.RenderOverlayConfig(d, cfg.overlay_size, cfg.overlay_size,
                                                                  workers=cfg.workers, quiet=True))
    timings["render_overlay"] = time.perf_counter() - t0
    return (robot_ds if robot_ds.is_dir() else None), (human_ds if human_ds.is_dir() else None)


def _scene_json(scene) -> dict:
    return json.loads(json.dumps(asdict(scene), default=float))


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True, default=_json_default) + "\n")
    tmp.rename(path)


def _json_default(v):
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(type(v))


__all__ = ["SynthWorldConfig", "SynthWorldResult", "run_synth_world", "INSTRUCTIONS", "episode_keys", "plan_events"]
