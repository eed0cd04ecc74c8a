"""Open-loop rows of the transfer benchmark: what the MoT predicts on held-out robot demos of every
variation (scripted, never trained on), beside the trivial baselines, at the same cells.

Per anchor (every clip stride ``s`` of each held-out demo, at the preset's control rate):

- keypoint error of the **acting hand** (u, v px of the stored frame; d mm) over the predicted
  frames 1..T-1 whose ground truth is valid;
- end-effector position error of the acting arm's actions (mm) over the chunk;
- video latent MSE of the future latent frames;
- the **goal error**: at the scripted grasp and place moments (``world.json`` ``events``) that
  fall inside the predicted horizon, the predicted grasp point (mean of the acting hand's thumb,
  index and middle tips, unprojected with their predicted depth into the rig base frame) against
  the true goal (the red block's centre at the grasp; the block's centre resting on the pad at
  the place) and against the goal the robot demos would have had (:func:`world.robot_goal_scene`).

``model_on_recorded_keypoints``: the run's Action Expert given the recorded future keypoints
instead of the Keypoint Expert's (its action error is the Action Expert's own).

Baselines at the same cells: ``copy`` (every future frame / action / latent = the current one)
and ``mean_demo`` (the mean of the robot training demos at the same time since their start;
latents have no mean-demo row). ``truth`` is the recorded future itself (its goal error is the
floor set by the clip frame nearest the event).

Aggregation: mean over an episode's anchors, then over the episodes of a variation.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..camera import transform_points
from ..skeleton import HANDS
from .hands import INDEX_TIP, MIDDLE_TIP, THUMB_TIP
from .world import Rig, Scene, robot_goal_scene

#: the predictors of every open-loop cell; RECORDED_KP: the run's Action Expert on the recorded
#: future keypoints (action error only: it measures the Action Expert without the Keypoint Expert)
RECORDED_KP = "model_on_recorded_keypoints"
PREDICTORS = ("model", RECORDED_KP, "copy", "mean_demo")
GOAL_EVENTS = ("grasp", "place")


def grasp_points(hand_keypoints: np.ndarray, rig: Rig) -> np.ndarray:
    """(..., 21, 4) keypoints of one hand (u, v fractions of the frame, d metres) -> (..., 3) grasp
    point in the rig base frame (metres): the mean of the thumb, index and middle tips unprojected
    with their depths."""
    intr = rig.intrinsics
    tips = np.asarray(hand_keypoints, np.float64)[..., [THUMB_TIP, INDEX_TIP, MIDDLE_TIP], :3]   # (..., 3, 3)
    px = tips[..., :2] * [intr.width, intr.height]
    cam = intr.unproject(px.reshape(-1, 2), tips[..., 2].reshape(-1))
    return transform_points(rig.T_base_camera, cam).reshape(tips.shape[:-2] + (3, 3)).mean(-2)


def goal_points(scene: Scene) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """event -> (true goal, the robot demos' goal), (3,) metres: the block centre at the grasp; the
    block centre resting on the pad at the place (pick_place)."""
    demo = robot_goal_scene(scene)

    def place(s: Scene) -> np.ndarray:
        p = s.pad
        return np.array([p.centre[0], p.centre[1], p.centre[2] + p.size[2] / 2 + s.block.size[2] / 2])

    out = {"grasp": (np.asarray(scene.block.centre, float), np.asarray(demo.block.centre, float))}
    if scene.task == "pick_place":
        out["place"] = (place(scene), place(demo))
    return out


@dataclass(frozen=True)
class HeldoutEpisode:
    """What scoring needs of one held-out demo: variation, scene, goal moments (control steps)."""

    variation: str
    scene: Scene
    events: dict[str, int]


def mean_trajectory(columns: list[np.ndarray]) -> np.ndarray:
    """Mean over episodes of (N_e, ...) arrays at the same step index, each held at its last
    step beyond its end -> (max N_e, ...)."""
    n = max(len(c) for c in columns)
    return np.mean([np.concatenate([c, np.repeat(c[-1:], n - len(c), axis=0)]) for c in columns], axis=0)


def _held(values: np.ndarray, steps: np.ndarray) -> np.ndarray:
    return values[np.clip(steps, 0, len(values) - 1)]


def score_anchor(anchor: int, stride: int, frames: int, action_len: int, hand: int, frame_size: tuple[int, int],
                 raw_keypoints: np.ndarray, raw_actions: np.ndarray, ee_cols: list[int],
                 predicted: dict[str, tuple[np.ndarray, np.ndarray]], latents: tuple[np.ndarray, np.ndarray] | None,
                 latent_valid: np.ndarray, events: dict[str, int], goals: dict, rig: Rig) -> dict:
    """Errors of every predictor at one anchor. predicted: name -> (keypoints (T, 2, 21, 4) units
    or None (a run without keypoint streams), actions (L_a, D) units); latents: (predicted, true) (C, F', H', W') or None. Returns
    {metric: {predictor: value}} with metrics ``keypoint.u``/``v`` (px), ``keypoint.d`` (mm),
    ``action.ee_position`` (mm), ``video.latent_mse``, ``goal.<event>.true`` / ``.demo`` (m); a
    metric is absent where the anchor has no ground truth for it."""
    height, width = frame_size
    steps = anchor + stride * np.arange(frames)
    ok = steps < len(raw_keypoints)
    ok[0] = False
    gt = raw_keypoints[np.minimum(steps, len(raw_keypoints) - 1), hand]              # (T, 21, 4)
    point_ok = ok[:, None] & (gt[..., 3] > 0.5)
    with_kp = {name: kp for name, (kp, _) in predicted.items() if kp is not None}
    out: dict[str, dict[str, float]] = {}
    if point_ok.any():
        scale = np.array([width, height, 1000.0])
        for name, kp in with_kp.items():
            err = np.abs(kp[:, hand, :, :3] - gt[..., :3]) * scale                     # (T, 21, 3)
            for c, key in enumerate(("u", "v", "d")):
                out.setdefault(f"keypoint.{key}", {})[name] = float(err[..., c][point_ok].mean())
    a_steps = anchor + np.arange(action_len)
    a_ok = a_steps < len(raw_actions)
    if a_ok.any():
        truth = raw_actions[a_steps[a_ok]][:, ee_cols]
        for name, (_, act) in predicted.items():
            out.setdefault("action.ee_position", {})[name] = float(
                1000 * np.linalg.norm(act[a_ok][:, ee_cols] - truth, axis=1).mean())
    lat_ok = np.asarray(latent_valid, bool).copy()
    lat_ok[0] = False
    if latents is not None and lat_ok.any():
        pred, true = latents
        mse = lambda z: float(((z - true) ** 2).mean(axis=(0, 2, 3))[lat_ok].mean())
        out["video.latent_mse"] = {"model": mse(pred), "copy": mse(np.repeat(true[:, :1], true.shape[1], axis=1))}
    for event, step in events.items():
        i = int(round((step - anchor) / stride))
        if event not in goals or not 1 <= i < frames or not ok[i]:
            continue
        true_goal, demo_goal = goals[event]
        hands = {name: kp[i, hand] for name, kp in with_kp.items()} | {"truth": raw_keypoints[steps[i], hand]}
        for name, kp in hands.items():
            p = grasp_points(kp, rig)
            out.setdefault(f"goal.{event}.true", {})[name] = float(np.linalg.norm(p - true_goal))
            out.setdefault(f"goal.{event}.demo", {})[name] = float(np.linalg.norm(p - demo_goal))
    return out


def aggregate_rows(rows: list[dict]) -> dict:
    """rows {"variation", "episode", "errors": score_anchor output} -> {variation: {metric:
    {predictor: mean}}}: the mean over each episode's anchors, then over the variation's episodes."""
    by_ep: dict[tuple[str, int], dict[str, dict[str, list[float]]]] = {}
    for r in rows:
        cell = by_ep.setdefault((r["variation"], r["episode"]), {})
        for metric, vals in r["errors"].items():
            for name, v in vals.items():
                cell.setdefault(metric, {}).setdefault(name, []).append(v)
    out: dict[str, dict[str, dict[str, list[float]]]] = {}
    for (variation, _), cell in by_ep.items():
        for metric, vals in cell.items():
            for name, v in vals.items():
                out.setdefault(variation, {}).setdefault(metric, {}).setdefault(name, []).append(float(np.mean(v)))
    return {var: {m: {n: float(np.mean(v)) for n, v in names.items()} for m, names in metrics.items()}
            for var, metrics in out.items()}


def heldout_episodes(world_dir: Path, dataset: Path, fps: float, control_hz: float) -> dict[int, HeldoutEpisode]:
    """episode index -> its variation, scene and goal moments (control steps) from ``world.json``."""
    from ..dataset.reader import DatasetReader
    from .world import scene_from_json

    record = json.loads((Path(world_dir) / "world.json").read_text())["robot"]
    out = {}
    for e in DatasetReader(dataset).skelpipe["episodes"]:
        rec = record[e["key"]]
        events = {k: int(round(v * control_hz / fps)) for k, v in rec.get("events", {}).items()}
        out[int(e["episode_index"])] = HeldoutEpisode(rec["variation"], scene_from_json(rec["scene"]), events)
    return out


def run_open_loop(run: Path, heldout_world: Path, train_dataset: Path, rig: Rig, acting: str, seed: int,
                  out: Path, steps: tuple[int, int, int] | None = None) -> dict:
    """Score one run on every held-out demo (see the module docstring) with the sampler's (V, K, A)
    Euler ``steps`` (default: the preset's); writes ``out`` (JSON) atomically and returns
    {"variations": aggregate_rows(...), "anchors": n}."""
    from skelwam_model.data.clips import columns_at_rate
    from skelwam_model.inference.evaluate import EvaluateConfig, evaluate
    from skelwam_model.modeling.config import Condition

    from ..dataset.files import atomic_write_text
    from ..dataset.reader import DatasetReader

    info = json.loads((Path(run) / "run.json").read_text())
    clip = info["model"]["clip"]
    stride, frames, hz = int(clip["stride"]), int(clip["num_frames"]), float(clip["control_hz"])
    action_len = stride * (frames - 1) + 1
    dataset = Path(heldout_world) / "datasets" / "robot"
    reader = DatasetReader(dataset)
    hand = HANDS.index(acting)
    names = list(reader.info["features"]["action"]["names"])
    ee_cols = [names.index(f"{acting}.ee.{c}") for c in "xyz"]
    frame_size = tuple(reader.info["features"]["observation.images.rgb"]["shape"][:2])
    episodes = heldout_episodes(heldout_world, dataset, reader.fps, hz)
    train = DatasetReader(train_dataset)
    cols = [columns_at_rate(train, e, hz, True) for e in range(train.num_episodes)]
    mean_kp, mean_act = mean_trajectory([c[0] for c in cols]), mean_trajectory([c[1] for c in cols])
    rows: dict[tuple[int, int], dict] = {}

    def on_anchor(p) -> None:
        ep = episodes[p.episode]
        steps = p.anchor + stride * np.arange(frames)
        a_steps = p.anchor + np.arange(action_len)
        predicted = {"model": (p.keypoints, p.actions),
                     "copy": (np.repeat(p.raw_keypoints[p.anchor][None], frames, 0),
                              np.repeat(p.raw_actions[p.anchor][None], action_len, 0)),
                     "mean_demo": (_held(mean_kp, steps), _held(mean_act, a_steps))}
        errors = score_anchor(p.anchor, stride, frames, action_len, hand, frame_size, p.raw_keypoints,
                              p.raw_actions, ee_cols, predicted, (p.latents, p.true_latents), p.latent_valid,
                              ep.events, goal_points(ep.scene), rig)
        rows[(p.episode, p.anchor)] = {"variation": ep.variation, "episode": p.episode, "anchor": p.anchor,
                                       "errors": errors}

    def on_recorded(p) -> None:                 # the Action Expert alone, on the recorded keypoints
        errors = score_anchor(p.anchor, stride, frames, action_len, hand, frame_size, p.raw_keypoints,
                              p.raw_actions, ee_cols, {RECORDED_KP: (None, p.actions)}, None, p.latent_valid,
                              {}, {}, rig)
        rows[(p.episode, p.anchor)]["errors"]["action.ee_position"].update(errors["action.ee_position"])

    common = dict(run=Path(run), datasets=(dataset,), seed=seed, steps=steps, threads=1, quiet=True)
    evaluate(EvaluateConfig(out=Path(out).parent / "evaluate", **common), on_anchor=on_anchor)
    if Condition(info["config"]["condition"]).has_keypoints:
        evaluate(EvaluateConfig(out=Path(out).parent / "evaluate_recorded_keypoints", recorded_keypoints=True,
                                **common), on_anchor=on_recorded)
    result = {"variations": aggregate_rows(list(rows.values())), "anchors": len(rows)}
    atomic_write_text(Path(out), json.dumps(result, indent=1) + "\n")
    return result


__all__ = ["PREDICTORS", "grasp_points", "goal_points", "score_anchor", "aggregate_rows", "run_open_loop",
           "mean_trajectory"]
