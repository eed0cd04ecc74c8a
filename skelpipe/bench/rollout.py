"""Closed-loop rollouts in the world: observe -> act (an action chunk) -> execute -> repeat until
success or the time limit.

- :class:`RobotWorldEnv` holds the simulator state and the robot's joint state. ``observe()``
  gives an :class:`Observation` whose RGB frame (the renderer), keypoints (the ingest FK:
  ``skelpipe.robot.rig.RigModel`` projected like ``ingest-robot``) and skeleton overlay (the
  ``render-overlay`` drawing code) are computed on first access. ``execute(chunk)`` takes action
  rows in the dataset's ``action`` layout and units (docs/format.md), solves the acting arm by IK
  (``ee_pose``) or takes the joints (``joints``), and steps the simulator.
- :class:`Policy`: ``reset(info)`` then ``act(obs) -> (k, D)`` float32 actions.
- Non-learned policies: :class:`OraclePolicy` (the scripted plan, privileged scene),
  :class:`WrongGoalPolicy` (the scripted plan of the robot demos' goals), :class:`ReplayPolicy`
  (a recorded action trajectory, ignores observations), :class:`RandomPolicy`. A trained run is
  :class:`learned_policy.RunPolicy`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np

from ..camera import project_points, transform_points
from ..keypoints import from_uvd
from ..overlay import FrameTransform, OverlayStyle, draw_overlay
from ..robot.actions import build_actions
from ..robot.rig import RigModel
from ..rotation6d import rotation_from_6d
from . import sim
from .render import render_scene
from .robot import WorldRobot
from .script import Planner
from .world import Rig, Scene, robot_goal_scene


@dataclass(frozen=True)
class EpisodeInfo:
    """What a policy gets at reset. scene: privileged (only the oracle may use it); instruction:
    the task text; state: (n_state,) initial joints; action_dim: D; fps: control rate; seed."""

    scene: Scene
    instruction: str
    state: np.ndarray
    action_dim: int
    fps: int
    seed: int


class Observation:
    """One observation at control step ``t``. Lazily computed: ``rgb`` (H, W, 3) uint8,
    ``keypoints`` (2, 21, 4) float32 (u, v normalised to the frame, d metres, valid),
    ``overlay`` (S, S, 3) uint8; eager: ``state`` (n_state,) radians."""

    def __init__(self, env: RobotWorldEnv, t: int):
        self._env = env
        self.t = t
        self.state = env.row.copy()
        self._block = env.sim_state.block
        self.instruction = env.instruction

    @cached_property
    def rgb(self) -> np.ndarray:
        caps, palms = self._env.robot.primitives(self.state)
        return render_scene(self._env.rig, self._env.scene, self._block, caps, palms)

    @cached_property
    def keypoints(self) -> np.ndarray:
        return fk_keypoints(self._env.rig_model, self._env.rig, self.state[None])[0]

    @cached_property
    def overlay(self) -> np.ndarray:
        intr = self._env.rig.intrinsics
        tf = FrameTransform.create("resize", intr.width, intr.height, self._env.overlay_size, self._env.overlay_size)
        return draw_overlay(tf.image(self.rgb), tf.keypoints(self.keypoints), tf.intrinsics(intr), self._env.style)


def fk_keypoints(rig_model: RigModel, rig: Rig, states: np.ndarray) -> np.ndarray:
    """(B, n_state) -> (B, 2, 21, 4) keypoints exactly as ``ingest-robot`` computes them."""
    kp = rig_model.forward(states).keypoints_base
    B = len(kp)
    cam = transform_points(rig.T_camera_base, kp.reshape(-1, 3))
    uvd = project_points(cam, rig.intrinsics).reshape(B, 2, 21, 3)
    uvd[..., 0] /= rig.intrinsics.width
    uvd[..., 1] /= rig.intrinsics.height
    return from_uvd(uvd, np.isfinite(kp).all(-1))


class ActionCodec:
    """Dataset action rows <-> (acting hand pose, hand joints) of an embodiment (ee_pose: hand-root
    frame only; joints: arm joints + all hand joints incl. coupled)."""

    def __init__(self, robot: WorldRobot, rig_model: RigModel):
        emb = robot.emb
        if emb.actions.layout == "ee_pose" and emb.actions.ee_frame != "hand_root":
            raise ValueError("the world executes ee_pose actions of the hand_root frame only")
        self.robot, self.layout = robot, emb.actions.layout
        self.offsets: dict[str, int] = {}
        col = 0
        for s in emb.sides():
            self.offsets[s] = col
            n_hand = len(emb.hands[s].joint_names) if s in emb.hands else 0
            if self.layout == "ee_pose":
                col += 9 + n_hand
            else:
                col += len(emb.arms[s].joint_names) + len(rig_model.hand_joint_names.get(s, []))
        self.dim = col
        hand = robot.hand
        self._actuated = [hand.chain.joint_names.index(j) for j in hand.joint_names]

    def encode(self, rows: np.ndarray, rig_model: RigModel) -> np.ndarray:
        """(T, n_state) state rows -> (T, D) float32 actions (the state they command)."""
        pose = rig_model.forward(rows)
        return build_actions(self.robot.emb, rows, pose.ee, pose.hand_joints_all)

    def decode(self, actions: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray]:
        """(k, D) -> (hand poses (k, 4, 4) or None, arm joints (k, 7) or None, hand joints (k, n))."""
        a = np.asarray(actions, dtype=np.float64)
        o = self.offsets[self.robot.acting]
        if self.layout == "ee_pose":
            T = np.repeat(np.eye(4)[None], len(a), axis=0)
            T[:, :3, 3] = a[:, o:o + 3]
            T[:, :3, :3] = rotation_from_6d(a[:, o + 3:o + 9])
            return T, None, a[:, o + 9:o + 9 + len(self.robot.hand.joint_names)]
        n_arm = 7
        hand_all = a[:, o + n_arm:o + n_arm + len(self.robot.hand.chain.joint_names)]
        return None, a[:, o:o + n_arm], hand_all[:, self._actuated]


class RobotWorldEnv:
    """The robot in one scene. ``reset(start_pose)`` puts the acting hand (open) there by IK."""

    def __init__(self, robot: WorldRobot, rig: Rig, scene: Scene, instruction: str, fps: int = 10,
                 overlay_size: int = 384, style: OverlayStyle = OverlayStyle()):
        self.robot, self.rig, self.scene, self.instruction, self.fps = robot, rig, scene, instruction, fps
        self.overlay_size, self.style = overlay_size, style
        self.rig_model = RigModel(robot.emb)
        self.codec = ActionCodec(robot, self.rig_model)
        self.q_closed = robot.hand.q_closed

    def reset(self, start_pose: np.ndarray) -> Observation:
        q_hand = np.zeros((1, len(self.robot.hand.joint_names)))
        rows, _ = self.robot.states_for(np.asarray(start_pose)[None], q_hand)
        self.row = rows[0]
        pose = self.robot.acting_pose(rows)
        kp = self.robot.hand.keypoints(pose, q_hand)
        self.sim_state = sim.SimState(pose[0], q_hand[0], 0.0, kp[0], self.scene.block)
        self.t, self.reached = 0, False
        self.executed_rows: list[np.ndarray] = []
        return Observation(self, 0)

    def closure(self, q_hand: np.ndarray) -> np.ndarray:
        """(k, n) hand joints -> (k,) closure in [0, 1] (projection on the closed grasp)."""
        return np.clip(q_hand @ self.q_closed / float(self.q_closed @ self.q_closed), 0.0, 1.0)

    def execute(self, chunk: np.ndarray, stop_on_success: bool = True, max_steps: int | None = None) -> int:
        """Execute action rows one step each; returns how many were executed."""
        poses, arm_q, q_hand = self.codec.decode(chunk)
        n = len(q_hand) if max_steps is None else min(len(q_hand), max_steps)
        arm_cols, hand_cols = self.robot.cols[self.robot.acting]
        lo, hi = self.robot.ik.limits[self.robot.ik.order].T
        if poses is not None:
            rows, _ = self.robot.states_for(poses[:n], np.clip(q_hand[:n], 0, None), self.row[arm_cols])
            arm = rows[:, arm_cols]
        else:
            arm = np.clip(arm_q[:n], lo, hi)
        hand_lo, hand_hi = 0.0, np.maximum(self.q_closed, 1e-6) * 1.2
        q_hand = np.clip(q_hand[:n], hand_lo, hand_hi)
        closure = self.closure(q_hand)
        rows = np.repeat(self.row[None], n, axis=0)
        rows[:, arm_cols], rows[:, hand_cols] = arm, q_hand
        reached_pose = self.robot.acting_pose(rows)
        kp = self.robot.hand.keypoints(reached_pose, q_hand)
        for i in range(n):
            self.sim_state = sim.step(self.sim_state, self.scene, reached_pose[i], q_hand[i], float(closure[i]), kp[i])
            self.reached = sim.stages_reached(self.sim_state, self.scene, self.reached)["reached"]
            self.row, self.t = rows[i], self.t + 1
            self.executed_rows.append(rows[i].copy())
            if stop_on_success and self.success():
                return i + 1
        return n

    def success(self) -> bool:
        return sim.is_success(self.sim_state, self.scene)

    def stages(self) -> dict[str, bool]:
        return sim.stages_reached(self.sim_state, self.scene, self.reached)

    def info(self, seed: int) -> EpisodeInfo:
        return EpisodeInfo(self.scene, self.instruction, self.row.copy(), self.codec.dim, self.fps, seed)


class Policy(Protocol):
    """A closed-loop policy. ``act`` returns (k, D) float32 actions in the dataset's layout."""

    def reset(self, info: EpisodeInfo) -> None: ...

    def act(self, obs: Observation) -> np.ndarray: ...


@dataclass
class RolloutResult:
    """success: the task predicate held (the rollout stops there); stages: PSR stages; steps:
    control steps executed; actions: (steps, D) executed actions; states: (steps + 1, n_state)."""

    success: bool
    stages: dict[str, bool]
    steps: int
    actions: np.ndarray
    states: np.ndarray

    def psr(self, task: str) -> float:
        names = sim.task_stages(task)
        return float(np.mean([self.stages[n] for n in names]))

    def to_json(self) -> dict:
        return {"success": self.success, "stages": self.stages, "steps": self.steps}


def rollout(env: RobotWorldEnv, policy: Policy, start_pose: np.ndarray, max_steps: int, seed: int = 0) -> RolloutResult:
    """Run ``policy`` from ``start_pose`` until success or ``max_steps`` control steps."""
    obs = env.reset(start_pose)
    policy.reset(env.info(seed))
    actions, states = [], [env.row.copy()]
    while env.t < max_steps and not env.success():
        chunk = np.asarray(policy.act(obs), dtype=np.float32).reshape(-1, env.codec.dim)
        if len(chunk) == 0:
            raise ValueError("policy returned an empty action chunk")
        done = env.execute(chunk, max_steps=max_steps - env.t)
        actions.append(chunk[:done])
        states.extend(env.executed_rows[-done:])
        obs = Observation(env, env.t)
    acts = np.concatenate(actions) if actions else np.zeros((0, env.codec.dim), np.float32)
    return RolloutResult(env.success(), env.stages(), env.t, acts, np.stack(states))


def start_pose(planner: Planner, scene: Scene, rng: np.random.Generator, jitter_m: float = 0.03) -> np.ndarray:
    """A randomised initial hand pose near the planner's start pose."""
    T = planner.start_pose(scene)
    T[:3, 3] += rng.uniform(-jitter_m, jitter_m, 3)
    return T


# ---- non-learned policies --------------------------------------------------------------------

def scripted_rows(env: RobotWorldEnv, planner: Planner, scene: Scene, state: np.ndarray) -> np.ndarray:
    """(T, n_state) state rows of the scripted plan for ``scene`` from the state ``state``
    (n_state,): the plan's hand poses solved by IK warm-started at the current arm joints."""
    robot = env.robot
    start = robot.acting_pose(state[None])[0]
    plan = planner.plan(scene, start)
    rows, _ = robot.states_for(plan.poses, robot.hand.closure_joints(plan.closure), state[robot.cols[robot.acting][0]])
    return rows


class OraclePolicy:
    """The scripted plan from the initial state, using the privileged scene; emits ``chunk``
    steps per call and holds the last action when the plan is exhausted."""

    def __init__(self, env: RobotWorldEnv, planner: Planner, chunk: int = 8):
        self.env, self.planner, self.chunk = env, planner, chunk

    def plan_scene(self, scene: Scene) -> Scene:
        """The scene the plan is made for (the true one)."""
        return scene

    def reset(self, info: EpisodeInfo) -> None:
        rows = scripted_rows(self.env, self.planner, self.plan_scene(info.scene), info.state)
        self.actions = self.env.codec.encode(rows, self.env.rig_model)
        self.i = 0

    def act(self, obs: Observation) -> np.ndarray:
        if self.i >= len(self.actions):
            return self.actions[-1:]
        out = self.actions[self.i:self.i + self.chunk]
        self.i += len(out)
        return out


class WrongGoalPolicy(OraclePolicy):
    """The scripted plan of what the robot demos do (:func:`world.robot_goal_scene`: their pad
    place, their block side) in the true scene: a policy that has learned the robot demos' goals
    and nothing else. A variation is robot-missing only where this fails."""

    def plan_scene(self, scene: Scene) -> Scene:
        return robot_goal_scene(scene)


class ReplayPolicy:
    """Replays a fixed action trajectory (T, D), e.g. a robot demo's ``action`` column, ignoring
    the observation; holds the last action at the end."""

    def __init__(self, actions: np.ndarray, chunk: int = 8):
        self.trajectory, self.chunk = np.asarray(actions, dtype=np.float32), chunk

    def reset(self, info: EpisodeInfo) -> None:
        self.i = 0

    def act(self, obs: Observation) -> np.ndarray:
        if self.i >= len(self.trajectory):
            return self.trajectory[-1:]
        out = self.trajectory[self.i:self.i + self.chunk]
        self.i += len(out)
        return out


class RandomPolicy:
    """Random actions: the acting hand pose random-walks (``step_m`` per step, small rotations)
    from the current pose and the hand joints are uniform between open and closed."""

    def __init__(self, env: RobotWorldEnv, chunk: int = 8, step_m: float = 0.02, seed: int = 0):
        self.env, self.chunk, self.step_m, self.base_seed = env, chunk, step_m, seed

    def reset(self, info: EpisodeInfo) -> None:
        self.rng = np.random.default_rng([self.base_seed, info.seed])

    def act(self, obs: Observation) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        env = self.env
        rows = np.repeat(obs.state[None], self.chunk, axis=0)
        T = env.robot.acting_pose(obs.state[None])[0]
        poses = []
        for _ in range(self.chunk):
            T = T.copy()
            T[:3, 3] += self.rng.normal(0, self.step_m, 3)
            T[:3, :3] = Rotation.from_rotvec(self.rng.normal(0, 0.05, 3)).as_matrix() @ T[:3, :3]
            poses.append(T)
        arm_cols, hand_cols = env.robot.cols[env.robot.acting]
        q_hand = self.rng.uniform(0, 1, (self.chunk, 1)) * env.q_closed[None]
        solved, _ = env.robot.states_for(np.stack(poses), q_hand, obs.state[arm_cols])
        rows[:, arm_cols], rows[:, hand_cols] = solved[:, arm_cols], q_hand
        return env.codec.encode(rows, env.rig_model)
