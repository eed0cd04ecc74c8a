"""A trained Skel-WAM run as a closed-loop policy in the world (the :class:`rollout.Policy` protocol).

Each call to :meth:`RunPolicy.act` builds the run's inputs from the world's observation exactly
as the datasets and training cut them, and samples with the run's sampler:

- video frame: the camera frame as the bags carry it (JPEG, quality 92) and as the robot
  dataset's RGB video stores it (one encode-decode with its codec settings, ``video.round_trip``),
  then the run condition's video: the skeleton overlay of ``render-overlay`` (drawn by
  ``skelpipe.overlay.draw_overlay`` at the datasets' overlay size, then its video's encode-decode)
  or the RGB; then ``resize_frame`` to the preset's image size and the run's VAE (the anchor
  latent). Without the two codec passes the policy's frames lacked the artefacts every training
  frame carries (docs/benchmark-transfer.md, design history);
- keypoints k_t: the ingest FK (``Observation.keypoints``), normalised with the run's statistics;
  the history ``t - s (H-1) .. t`` (in seconds: ``s / control_hz``) from the keypoints seen so far,
  earlier frames filled with the invalid-keypoint value as training fills them;
- text: the task instruction through the run's text encoder.

The sampled chunk (L_a, D) is at the preset's control rate (e.g. 30 Hz); the world steps at its
own rate (e.g. 10 Hz), so the rows at the world's step times are taken (the same linear time base
training resampled the datasets with) and the first ``execute_s`` seconds are executed before the
next observation (receding horizon). Noise: one generator per call, seeded by (seed, episode seed,
call index), so a rollout is deterministic under its seed.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..dataset.stats import ActionNorm, KeypointStats
from ..dataset.work import Dataset
from ..keypoints import denormalise, normalise
from ..video import round_trip
from .configs import EXECUTE_S
from .rollout import EpisodeInfo, Observation, fk_keypoints


def camera_frame(rgb: np.ndarray, quality: int = 92) -> np.ndarray:
    """(H, W, 3) uint8 -> the same frame after the bags' JPEG round trip (what ingest decodes)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def chunk_rows(action_len: int, control_hz: float, world_fps: float, execute_s: float) -> np.ndarray:
    """Row indices of a (action_len, D) chunk at ``control_hz`` that fall on the world's steps,
    for the first ``execute_s`` seconds (at least one row)."""
    n = max(1, int(round(execute_s * world_fps)))
    rows = np.round(np.arange(n) * control_hz / world_fps).astype(np.int64)
    return rows[rows < action_len]


class RunPolicy:
    """A training run folder as a policy. env: the :class:`rollout.RobotWorldEnv` (its overlay
    size must be the datasets' overlay size); seed: sampler noise; execute_s: seconds executed per
    chunk; steps: (V, K, A) Euler steps (default: the preset's); oracle_keypoints: a planner
    whose scripted plan (made at reset from the privileged scene) gives the future keypoints the
    Action Expert acts on instead of the Keypoint Expert's (the oracle-keypoint row)."""

    def __init__(self, run_dir: str | Path, env, seed: int = 0, execute_s: float = EXECUTE_S,
                 steps: tuple[int, int, int] | None = None, oracle_keypoints=None):
        import torch

        from skelwam_model.data.cache import EncoderSpec, build_text_encoder
        from skelwam_model.data.clips import invalid_keypoints
        from skelwam_model.inference.predict import load_vae
        from skelwam_model.inference.sampler import Steps
        from skelwam_model.weights.checkpoints import load_model

        self.torch = torch
        self.model, self.info = load_model(Path(run_dir))
        mcfg = self.model.cfg
        self.clip, self.condition = mcfg.clip, mcfg.condition
        self.kp_stats = KeypointStats.from_json(self.info["keypoint_stats"])
        self.action_norm = ActionNorm.from_json(self.info["action"])
        if len(self.action_norm.names) != env.codec.dim:
            raise ValueError(f"{run_dir}: the run's actions have {len(self.action_norm.names)} dimensions, "
                             f"the world's embodiment {env.codec.dim}")
        self.invalid_kp = invalid_keypoints(self.kp_stats)
        self.vae = load_vae(Path(run_dir), self.info)
        self.text_encoder, _ = build_text_encoder(EncoderSpec.from_json(self.info["config"]["encoders"]),
                                                  mcfg.video.text_dim, mcfg.video.text_len)
        self.steps = Steps(*steps) if steps else None
        self.env, self.seed, self.execute_s = env, seed, execute_s
        self.rows = chunk_rows(self.clip.action_len, self.clip.control_hz, env.fps, execute_s)
        # history offsets in world steps, oldest first, ending at 0 (the current frame)
        stride_steps = self.clip.stride * env.fps / self.clip.control_hz
        self.history_offsets = np.round(stride_steps * np.arange(self.clip.history - 1, -1, -1)).astype(np.int64)
        self.future_offsets = np.round(stride_steps * np.arange(self.clip.num_frames)).astype(np.int64)
        self.predicted: list[tuple[int, np.ndarray]] = []   # (world step, (T, 2, 21, 4) keypoints in units)
        self.oracle_keypoints = oracle_keypoints
        # every training frame went through the robot dataset's codec twice (its RGB video, the
        # overlay video): the policy's frames go through it too
        robot = Dataset.open(self.info["datasets"]["robot"][0]["path"])
        self.video_settings, self.video_fps = robot.spec.video, robot.spec.fps
        if oracle_keypoints is not None and not self.condition.has_keypoints:
            raise ValueError(f"{run_dir}: condition {self.condition.value} has no keypoints to replace")

    def reset(self, info: EpisodeInfo) -> None:
        from .rollout import scripted_rows

        self.text = self.text_encoder.encode([info.instruction])                 # (1, L, text_dim)
        self.episode_seed, self.calls = info.seed, 0
        self.start_state = info.state.copy()
        self.predicted = []
        self.plan_keypoints = None
        if self.oracle_keypoints is not None:                                     # (T_plan, 2, 21, 4) units
            rows = scripted_rows(self.env, self.oracle_keypoints, info.scene, info.state)
            self.plan_keypoints = fk_keypoints(self.env.rig_model, self.env.rig, rows)
            robot = self.env.robot
            self.plan_pose = robot.acting_pose(rows)[:, :3, 3]                    # (T_plan, 3) m
            self.plan_closure = self.env.closure(rows[:, robot.cols[robot.acting][1]])
            self.plan_step = -1                                                   # the start state

    def plan_progress(self, state: np.ndarray) -> int:
        """The plan step the robot is at: the nearest plan state to ``state`` (hand-root position,
        plus 5 cm per unit of closure) among the next 2 s of the plan, never going back (-1: the
        start). The oracle keypoints continue the plan from there, so a robot that lags behind
        the plan is not handed keypoints it has not reached yet."""
        robot = self.env.robot
        pos = robot.acting_pose(state[None])[0, :3, 3]
        closure = float(self.env.closure(state[None, robot.cols[robot.acting][1]])[0])
        lo = max(0, self.plan_step)
        hi = min(len(self.plan_pose), lo + 2 * self.env.fps + 1)
        cost = (np.linalg.norm(self.plan_pose[lo:hi] - pos, axis=1)
                + 0.05 * np.abs(self.plan_closure[lo:hi] - closure))
        self.plan_step = max(self.plan_step, lo + int(np.argmin(cost)))
        return self.plan_step

    def planned_future(self, obs: Observation) -> np.ndarray:
        """(T, 2, 21, 4) normalised keypoints of the scripted plan at the clip frames after the
        plan step the robot is at (plan row j is the state after step j; the plan holds its last
        state after it ends)."""
        j = self.plan_progress(obs.state)
        steps = np.clip(j + self.future_offsets, 0, len(self.plan_keypoints) - 1)
        return normalise(self.plan_keypoints[steps], self.kp_stats).astype(np.float32)

    def frame(self, obs: Observation) -> np.ndarray:
        """The run condition's video frame at the preset size, (h, w, 3) uint8."""
        from skelwam_model.weights.vae import resize_frame

        from ..overlay import FrameTransform, draw_overlay

        rgb = round_trip(camera_frame(obs.rgb), self.video_settings, self.video_fps)   # ingest's RGB video
        env = self.env
        intr = env.rig.intrinsics
        tf = FrameTransform.create("resize", intr.width, intr.height, env.overlay_size, env.overlay_size)
        if self.condition.video_feature.endswith("overlay"):
            image = draw_overlay(tf.image(rgb), tf.keypoints(obs.keypoints), tf.intrinsics(intr), env.style)
            image = round_trip(image, self.video_settings, self.video_fps)     # render-overlay's video
        else:
            image = rgb
        return resize_frame(image, self.clip.image_size)

    def history(self, obs: Observation) -> np.ndarray:
        """(H, 2, 21, 4) normalised keypoints at world steps t - offsets (the ingest FK of the states
        the rollout went through); steps before the start are the invalid-keypoint value."""
        states = [self.start_state] + list(self.env.executed_rows)            # state at step j = states[j]
        steps = obs.t - self.history_offsets
        out = np.repeat(self.invalid_kp[None], len(steps), axis=0)
        ok = steps >= 0
        if ok.any():
            rows = np.stack([states[j] for j in steps[ok]])
            out[ok] = normalise(fk_keypoints(self.env.rig_model, self.env.rig, rows), self.kp_stats)
        return out.astype(np.float32)

    def act(self, obs: Observation) -> np.ndarray:
        torch = self.torch
        from skelwam_model.inference.sampler import Observation as ModelObservation
        from skelwam_model.inference.sampler import sample
        from skelwam_model.weights.vae import frames_to_tensor

        with torch.no_grad():
            anchor = self.vae.encode(frames_to_tensor(self.frame(obs)[None]))   # (1, C, 1, h, w)
            keypoints = history = None
            if self.condition.has_keypoints:
                k = normalise(obs.keypoints[None], self.kp_stats)[0]
                keypoints = torch.from_numpy(k[None])
                history = torch.from_numpy(self.history(obs)[None])
            gen = torch.Generator().manual_seed(int(np.random.SeedSequence(
                [self.seed, self.episode_seed, self.calls]).generate_state(1)[0]))
            future = None if self.plan_keypoints is None else torch.from_numpy(self.planned_future(obs)[None])
            pred = sample(self.model, ModelObservation(anchor, keypoints, history, self.text), self.steps,
                          generator=gen, keypoints=future)
        self.calls += 1
        if pred.keypoints is not None:
            self.predicted.append((obs.t, denormalise(pred.keypoints[0].numpy(), self.kp_stats)))
        actions = self.action_norm.denormalise(pred.actions[0].numpy())          # (L_a, D) dataset units
        return actions[self.rows]
