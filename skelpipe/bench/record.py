"""One closed-loop rollout of the transfer protocol as a Rerun recording (``skelpipe bench view-rollout``).

The rollout is rerun exactly (same initial state, same seeds: the actions hash matches the one in
``results.json``). Logged on the ``frame_index`` / ``time`` timelines (world steps):

- ``world/camera/image``: the rendered camera frame at every policy call;
- ``world/camera/image/observed/skeleton``: the ingest-FK keypoints of every executed state;
- ``world/camera/image/predicted/skeleton``: at every call of a run with keypoint streams, the
  sampled future keypoints (clip frames t + s i, at their world steps), so one can see whether the
  prediction heads for the block or for where the block was in the robot demos;
- ``series/block_z``: the block centre height (m) and ``series/held`` (1 = held) after each
  executed chunk.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import rerun as rr

from ..errors import BadInput
from ..progress import echo
from ..viz import CAMERA_ENTITY, IMAGE_ENTITY, annotation_context, log_keypoints
from .configs import TransferConfig, ViewRolloutConfig


class _Recorder:
    """Wraps a policy: logs each observation, then the policy's predicted keypoints (if any)."""

    def __init__(self, policy, rec: rr.RecordingStream, fps: int):
        self.policy, self.rec, self.fps = policy, rec, fps

    def reset(self, info) -> None:
        self.policy.reset(info)

    def act(self, obs):
        self.rec.set_time("frame_index", sequence=obs.t)
        self.rec.set_time("time", duration=obs.t / self.fps)
        self.rec.log(IMAGE_ENTITY, rr.Image(obs.rgb))
        chunk = self.policy.act(obs)
        predicted = getattr(self.policy, "predicted", None)
        if predicted and predicted[-1][0] == obs.t:
            kp = predicted[-1][1]
            clip = self.policy.clip
            step = clip.stride * self.fps / clip.control_hz           # world steps between clip frames
            for i in range(1, len(kp)):
                log_keypoints(self.rec, kp[i:i + 1], self.policy.env.rig.intrinsics, self.fps,
                              image_entity=f"{IMAGE_ENTITY}/predicted_from_t{obs.t}", camera_entity=None,
                              first_frame=int(round(obs.t + i * step)))
        return chunk


def run_view_rollout(cfg: ViewRolloutConfig) -> dict:
    """``skelpipe bench view-rollout``: :func:`record_rollout` for a finished benchmark folder,
    checking first that it has the task and variation asked for."""
    results = cfg.out / "results.json"
    if not results.is_file():
        raise BadInput(cfg.out, "is not a finished `skelpipe bench transfer` folder (no results.json)")
    bench = TransferConfig.from_json(json.loads(results.read_text())["config"], cfg.out)
    task = cfg.task or bench.tasks[0]
    if task not in bench.tasks or cfg.variation not in bench.variations:
        raise BadInput(cfg.out, f"has no rollouts of task {task!r}, variation {cfg.variation!r}; it has tasks "
                                f"{', '.join(bench.tasks)} and variations {', '.join(bench.variations)}")
    path = cfg.rrd or cfg.out / "rrd" / f"{cfg.policy}-s{cfg.seed}-{task}-{cfg.variation}-{cfg.index}.rrd"
    info = record_rollout(bench, cfg.policy, cfg.seed, task, cfg.variation, cfg.index, path)
    echo(f"{path}: success {info['success']}, {info['steps']} steps, stages {info['stages']}", markup=False)
    return info


def record_rollout(cfg, policy_name: str, seed: int, task: str, variation: str, index: int, out: Path) -> dict:
    """Rerun rollout ``index`` of (policy, seed, task, variation) and write ``out`` (.rrd). Returns
    {"success", "stages", "steps", "actions_sha", "rrd"}."""
    from .generate import INSTRUCTIONS
    from .protocol import (
        actions_digest,
        make_policy,
        replay_trajectories,
        rollout_states,
        world_objects,
        world_settings,
    )
    from .rollout import RobotWorldEnv, fk_keypoints, rollout

    fps, overlay_size = world_settings(cfg)
    robot, rig, planner = world_objects(cfg, fps)
    scene, start = rollout_states(cfg, task, variation, index, planner)
    env = RobotWorldEnv(robot, rig, scene, INSTRUCTIONS[task], fps=fps, overlay_size=overlay_size)
    demos = replay_trajectories(Path(cfg.out) / "world" / "datasets" / "robot") if policy_name == "replay" else None
    policy = make_policy(cfg, policy_name, seed, index, env, planner, demos)
    max_steps = int(np.ceil(cfg.time_limit * len(planner.plan(scene, start).poses)))

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    rec = rr.RecordingStream("skelpipe-bench-rollout", recording_id=f"{policy_name}-s{seed}-{task}-{variation}-{index}")
    rec.save(str(tmp))
    intr = rig.intrinsics
    rec.log("world", rr.ViewCoordinates.RDF, static=True)
    rec.log(IMAGE_ENTITY, annotation_context(), static=True)
    rec.log(IMAGE_ENTITY, rr.Pinhole(image_from_camera=intr.K, resolution=[intr.width, intr.height],
                                     camera_xyz=rr.ViewCoordinates.RDF), static=True)
    blocks: list[tuple[int, float, float]] = []
    original_execute = env.execute

    def execute(chunk, stop_on_success=True, max_steps=None):        # unchanged, then note the block
        n = original_execute(chunk, stop_on_success, max_steps)
        blocks.append((env.t, env.sim_state.block.centre[2], float(env.sim_state.held)))
        return n

    env.execute = execute
    res = rollout(env, _Recorder(policy, rec, fps), start, max_steps=max_steps, seed=index)
    log_keypoints(rec, fk_keypoints(env.rig_model, rig, res.states), intr, fps,
                  image_entity=f"{IMAGE_ENTITY}/observed", camera_entity=f"{CAMERA_ENTITY}/observed")
    for t, z, is_held in blocks:
        rec.set_time("frame_index", sequence=t)
        rec.set_time("time", duration=t / fps)
        rec.log("series/block_z", rr.Scalars([z]))
        rec.log("series/held", rr.Scalars([is_held]))
    rec.flush()
    rec.disconnect()
    tmp.replace(out)
    return {"success": bool(res.success), "stages": res.stages, "steps": int(res.steps),
            "actions_sha": actions_digest(res.actions), "rrd": str(out)}
