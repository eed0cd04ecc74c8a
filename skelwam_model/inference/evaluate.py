"""Batched open-loop evaluation of a trained run on dataset episodes (seen in training or not).

For every anchor ``t`` (every ``anchor_stride``-th control step of each chosen episode; datasets
of another frame rate are resampled to the preset's control rate as training does) the inputs are
cut exactly as training and ``predict`` cut them, V -> K -> A is sampled with the run's sampler
and the prediction is compared with the recorded future (metrics: :mod:`.metrics`). Each anchor's
noise comes from its own generator seeded by (seed, dataset, episode, anchor), so the numbers do
not depend on the batch size or on which other anchors are evaluated.

Aggregation: a metric's value for an episode is the mean over every valid (anchor, step) cell of
that episode; the headline mean is the mean over episodes, with a seeded 95 % percentile
bootstrap interval over episodes; the per-step curve is the mean over all anchors at each step.

Output folder (default ``RUN/eval/<dataset names>``): ``eval.json`` (everything), ``eval.md``
(the tables), ``eval.png`` (error vs chunk step); with ``rrd`` the ``evaluate`` stage adds ``worst/*.rrd`` (via
``skelpipe.stages.predict``) for the worst anchors.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from skelpipe.dataset.files import atomic_write_text
from skelpipe.dataset.reader import DatasetReader
from skelpipe.dataset.schema import RGB_FEATURE
from skelpipe.dataset.stats import ActionNorm, KeypointStats
from skelpipe.errors import BadConfig, BadInput
from skelpipe.keypoints import normalise

from ..data.cache import DatasetCache, EncoderSpec, build_text_encoder, cache_dir_for
from ..data.clips import (
    EpisodeData,
    action_indices,
    build_clip,
    clip_frame_indices,
    columns_at_rate,
    episode_task,
    invalid_keypoints,
    take,
)
from ..data.timebase import control_length
from ..modeling.config import Condition
from ..weights.checkpoints import load_model
from . import metrics as M
from .config import EvaluateConfig
from .predict import load_vae
from .sampler import Observation, Steps, sample

# metric -> (unit, meaning); the action joint metric is "hand_joints" (ee_pose layout) or "joints"
METRICS: dict[str, tuple[str, str]] = {
    "action.ee_position": ("mm", "end-effector position error (Euclidean, mean over arms)"),
    "action.ee_rotation": ("deg", "end-effector rotation error (geodesic angle, mean over arms)"),
    "action.hand_joints": ("rad", "hand joint angle error (mean absolute)"),
    "action.joints": ("rad", "joint angle error (mean absolute; joints layout)"),
    "keypoint.u": ("px", "keypoint u error, pixels of the stored frame width (valid points)"),
    "keypoint.v": ("px", "keypoint v error, pixels of the stored frame height (valid points)"),
    "keypoint.d": ("mm", "keypoint depth error (valid points)"),
    "keypoint.validity_accuracy": ("1", "fraction of points whose predicted validity is right"),
    "video.latent_mse": ("latent^2", "MSE of the predicted future video latents"),
}


@dataclass(frozen=True)
class EvalResult:
    """metrics: name -> {"mean", "ci95", "unit"}; per_step: name -> list (nan = no valid data);
    per_episode: rows {"dataset", "episode", "anchors", name: value}; anchors: count evaluated;
    seconds: sampling wall time; files: {"json", "md", "png"} (the ``evaluate`` stage adds "rrd":
    [...]); worst_anchors: the ``worst`` anchors' records (``eval.json``'s "worst_anchors")."""

    metrics: dict[str, dict]
    per_step: dict[str, list[float]]
    per_episode: list[dict]
    anchors: int
    seconds: float
    files: dict[str, object] = field(default_factory=dict)
    worst_anchors: list[dict] = field(default_factory=list)

    @property
    def anchors_per_s(self) -> float:
        return self.anchors / self.seconds if self.seconds > 0 else float("nan")


def anchor_seed(seed: int, dataset: int, episode: int, anchor: int) -> int:
    """The sampler seed of one anchor (independent of batch composition)."""
    return int(np.random.SeedSequence([seed, dataset, episode, anchor]).generate_state(1, np.uint64)[0] >> 1)


# ---- per-dataset context ------------------------------------------------------------------------

@dataclass
class _Source:
    index: int
    root: Path
    reader: DatasetReader
    cache: DatasetCache
    episodes: tuple[int, ...]
    frame_size: tuple[int, int]           # (height, width) px of the stored frames
    parts: M.ActionParts | None            # None: no actions (human data)


def _open_source(index: int, root: Path, cfg: EvaluateConfig, info: dict, clip, condition: Condition,
                 action_norm: ActionNorm, anchor_stride: int) -> _Source:
    reader = DatasetReader(root)
    feature = condition.video_feature
    if feature not in reader.video_keys:
        raise BadInput(root, f"has no video {feature!r} (the run's condition {condition.value} needs it)")
    episodes = cfg.episodes if cfg.episodes is not None else tuple(range(reader.num_episodes))
    bad = [e for e in episodes if e >= reader.num_episodes]
    if bad:
        raise BadConfig(None, f"episodes: {bad[0]} is out of range; {root} has {reader.num_episodes} "
                              "episodes (0-based)")
    parts = None
    if "action" in reader.info["features"]:
        names = tuple(reader.info["features"]["action"].get("names") or ())
        if names != action_norm.names:
            raise BadInput(root, "its action names differ from the run's; errors would compare other dimensions")
        layout = (reader.episode_meta(0).get("action") or {}).get("layout", "ee_pose")
        try:
            parts = M.ActionParts.from_names(names, layout)
        except ValueError as exc:
            raise BadInput(root, str(exc)) from None
    h, w = reader.info["features"].get(RGB_FEATURE, reader.info["features"][feature])["shape"][:2]
    spec = EncoderSpec.from_json(info["config"]["encoders"])
    cache = DatasetCache(root, clip, info["encoders"]["vae"], info["encoders"]["text"], anchor_stride,
                         spec.latent_dtype, cache_dir_for(root, cfg.cache_dir), video_key=feature)
    return _Source(index, Path(root), reader, cache, tuple(episodes), (int(h), int(w)), parts)


@dataclass
class _Episode:
    raw_keypoints: np.ndarray           # (N, 2, 21, 4) dataset units
    raw_actions: np.ndarray | None      # (N, D) dataset units
    data: EpisodeData                   # normalised


def _load_episode(src: _Source, ep: int, kp_stats: KeypointStats, action_norm: ActionNorm, hz: float) -> _Episode:
    """The recorded columns at the control rate ``hz`` (resampled as training does) and normalised."""
    raw_kp, raw_actions = columns_at_rate(src.reader, ep, hz, src.parts is not None)
    data = EpisodeData(normalise(raw_kp, kp_stats), None if raw_actions is None else action_norm.normalise(raw_actions),
                       episode_task(src.reader, ep))
    return _Episode(raw_kp, raw_actions, data)


def keypoints_in_units(x: np.ndarray, stats: KeypointStats) -> np.ndarray:
    """(..., 4) normalised predicted keypoints -> u, v (fractions), d (m) for every point, valid 0/1.

    Unlike :func:`skelpipe.keypoints.denormalise` the coordinates of points predicted invalid are
    kept, so position errors measure positions and validity is scored on its own."""
    x = np.asarray(x, np.float32)
    coords = x[..., :3] * np.asarray(stats.std, np.float32) + np.asarray(stats.mean, np.float32)
    return np.concatenate([coords, (x[..., 3:4] > 0).astype(np.float32)], axis=-1)


# ---- the evaluation ----------------------------------------------------------------------------

def clip_errors(pred_actions: np.ndarray | None, pred_keypoints: np.ndarray | None, pred_latents: np.ndarray,
                raw_actions: np.ndarray | None, raw_keypoints: np.ndarray, anchor: int, clip,
                parts: M.ActionParts | None, frame_size: tuple[int, int], latents: np.ndarray,
                latent_valid: np.ndarray) -> dict[str, np.ndarray]:
    """All metrics of one anchor, each a per-step array (nan at steps without ground truth).

    pred_actions (L_a, D) and pred_keypoints (T, 2, 21, 4) in dataset units (None: not predicted);
    raw_actions (N, D) / raw_keypoints (N, 2, 21, 4): the episode's recorded columns; pred_latents,
    latents (C, F', H', W'): predicted and encoded; latent_valid (F',). The observed frame 0
    (keypoints, latent) is given to the model, so it is not scored."""
    out: dict[str, np.ndarray] = {}
    if pred_actions is not None and parts is not None and raw_actions is not None:
        gt, valid = take(raw_actions, action_indices(anchor, clip), 0.0)
        out.update({f"action.{k}": v for k, v in M.action_errors(pred_actions, gt, valid, parts).items()})
    if pred_keypoints is not None:
        gt, valid = take(raw_keypoints, clip_frame_indices(anchor, clip), 0.0)
        valid[0] = False
        out.update({f"keypoint.{k}": v for k, v in M.keypoint_errors(pred_keypoints, gt, valid, frame_size).items()})
    lat_valid = np.asarray(latent_valid, bool).copy()
    lat_valid[0] = False
    out["video.latent_mse"] = M.latent_mse(pred_latents, latents, lat_valid)
    return out


def primary_metric(names) -> str:
    """The metric that ranks anchors for the worst-anchor recordings."""
    for name in ("action.ee_position", "action.joints", "action.hand_joints", "keypoint.u", "video.latent_mse"):
        if name in names:
            return name
    raise ValueError("no metric")


def summarise(per_anchor: list[dict], seed: int) -> tuple[dict, dict, list[dict]]:
    """per_anchor rows {"dataset", "episode", "anchor", "errors": {name: (L,) array}} ->
    (metrics {name: {"mean", "ci95", "unit"}}, per_step {name: list}, per_episode rows)."""
    names = sorted({n for r in per_anchor for n in r["errors"]})
    episodes: dict[tuple[str, int], list[dict]] = {}
    for r in per_anchor:
        episodes.setdefault((r["dataset"], r["episode"]), []).append(r)
    per_episode = []
    for (dataset, ep), rows in episodes.items():
        row = {"dataset": dataset, "episode": ep, "anchors": len(rows)}
        for n in names:
            cells = [r["errors"][n] for r in rows if n in r["errors"]]
            row[n] = float(M.nanmean(np.concatenate(cells))) if cells else float("nan")
        per_episode.append(row)
    metrics, per_step = {}, {}
    for n in names:
        values = np.array([row[n] for row in per_episode])
        metrics[n] = {"mean": float(M.nanmean(values)), "ci95": list(M.bootstrap_ci(values, seed)),
                      "unit": METRICS[n][0]}
        per_step[n] = M.nanmean(np.stack([r["errors"][n] for r in per_anchor if n in r["errors"]]), axis=0).tolist()
    return metrics, per_step, per_episode


@dataclass(frozen=True)
class AnchorPrediction:
    """One evaluated anchor, for callers that score predictions their own way. dataset_index,
    episode, anchor: where (anchor in control steps); actions (L_a, D) and keypoints
    (T, 2, 21, 4) predicted in dataset units (keypoints: u, v fractions, d metres, valid 0/1;
    None where not predicted); latents / true_latents (C, F', H', W') predicted and encoded;
    latent_valid (F',); raw_keypoints (N, 2, 21, 4) / raw_actions (N, D) the episode's recorded
    columns at the control rate."""

    dataset_index: int
    episode: int
    anchor: int
    actions: np.ndarray | None
    keypoints: np.ndarray | None
    latents: np.ndarray
    true_latents: np.ndarray
    latent_valid: np.ndarray
    raw_keypoints: np.ndarray
    raw_actions: np.ndarray | None


@torch.no_grad()
def evaluate(cfg: EvaluateConfig, progress: Callable[[str, int, int], None] | None = None,
             on_anchor: Callable[[AnchorPrediction], None] | None = None) -> EvalResult:
    """Evaluate, write the files; ``progress(phase, done, total)`` is called after every episode
    encoded (phase "encode", only where the latent cache lacks it) and every batch ("evaluate");
    ``on_anchor`` gets every anchor's :class:`AnchorPrediction`."""
    torch.set_num_threads(cfg.threads)
    model, info = load_model(cfg.run)
    mcfg = model.cfg
    clip = mcfg.clip
    condition = mcfg.condition
    kp_stats = KeypointStats.from_json(info["keypoint_stats"])
    action_norm = ActionNorm.from_json(info["action"])
    invalid_kp = invalid_keypoints(kp_stats)
    stride = cfg.anchor_stride or clip.stride
    spec = EncoderSpec.from_json(info["config"]["encoders"])
    vae = load_vae(cfg.run, info)
    text_encoder, _ = build_text_encoder(spec, mcfg.video.text_dim, mcfg.video.text_len)
    sources = [_open_source(i, Path(root), cfg, info, clip, condition, action_norm, stride)
               for i, root in enumerate(cfg.datasets)]
    todo = sum(len(src.cache.missing(src.episodes)[0]) for src in sources)
    encoded = 0

    def one_encoded() -> None:
        nonlocal encoded
        encoded += 1
        if progress is not None:
            progress("encode", encoded, todo)

    for src in sources:                       # the run's VAE on the run's video, once per episode
        src.cache.encode(vae, text_encoder, progress=one_encoded, episodes=src.episodes)
    hz = clip.control_hz                      # anchors and steps count control steps (like training)
    refs = [(src, ep, a) for src in sources for ep in src.episodes
            for a in range(0, control_length(int(src.reader.episodes[ep]["length"]), src.reader.fps, hz), stride)]
    steps = Steps(*cfg.steps) if cfg.steps else None

    per_anchor: list[dict] = []
    loaded: dict[tuple[int, int], _Episode] = {}
    seconds = 0.0
    for first in range(0, len(refs), cfg.batch_size):
        batch = refs[first:first + cfg.batch_size]
        keep = {(s.index, e) for s, e, _ in batch}
        loaded = {k: v for k, v in loaded.items() if k in keep}
        clips, lats, texts, gens = [], [], [], []
        for src, ep, a in batch:
            if (src.index, ep) not in loaded:
                loaded[(src.index, ep)] = _load_episode(src, ep, kp_stats, action_norm, hz)
            clips.append(build_clip(loaded[(src.index, ep)].data, a, clip, invalid_kp, mcfg.action.action_dim))
            lats.append(src.cache.latents(ep, a))
            texts.append(src.cache.text([clips[-1].task])[0])
            gens.append(torch.Generator().manual_seed(anchor_seed(cfg.seed, src.index, ep, a)))
        latents = torch.from_numpy(np.stack([z for z, _ in lats]))
        with_kp = condition.has_keypoints
        obs = Observation(anchor_latent=latents[:, :, :1],
                          keypoints=torch.from_numpy(np.stack([c.keypoints[0] for c in clips])) if with_kp else None,
                          history=torch.from_numpy(np.stack([c.keypoint_history for c in clips])) if with_kp else None,
                          text=torch.stack(texts))
        recorded = None
        if cfg.recorded_keypoints:
            if not with_kp:
                raise BadConfig(cfg.run, f"recorded keypoints: condition {condition.value} has no keypoint streams")
            recorded = torch.from_numpy(np.stack([c.keypoints for c in clips]))
        t0 = time.perf_counter()
        pred = sample(model, obs, steps, generator=gens, keypoints=recorded,
                      video_latents=latents if cfg.recorded_video else None)
        seconds += time.perf_counter() - t0
        for i, (src, ep, a) in enumerate(batch):
            episode = loaded[(src.index, ep)]
            actions = action_norm.denormalise(pred.actions[i].numpy())
            keypoints = None if pred.keypoints is None else keypoints_in_units(pred.keypoints[i].numpy(), kp_stats)
            errors = clip_errors(actions, keypoints, pred.video_latents[i].numpy(), episode.raw_actions,
                                 episode.raw_keypoints, a, clip, src.parts, src.frame_size, lats[i][0], lats[i][1])
            if on_anchor is not None:
                on_anchor(AnchorPrediction(src.index, ep, a, actions, keypoints, pred.video_latents[i].numpy(),
                                           lats[i][0], lats[i][1], episode.raw_keypoints, episode.raw_actions))
            per_anchor.append({"dataset": str(src.root), "dataset_index": src.index, "episode": ep, "anchor": a,
                               "errors": errors})
        if progress is not None:
            progress("evaluate", min(first + cfg.batch_size, len(refs)), len(refs))
    if not per_anchor:
        raise BadInput(cfg.datasets[0], "no anchors to evaluate (empty episodes)")

    metrics, per_step, per_episode = summarise(per_anchor, cfg.seed)
    out = Path(cfg.out) if cfg.out else Path(cfg.run) / "eval" / "+".join(d.name for d in cfg.datasets)
    worst = worst_anchors(per_anchor, cfg.worst)
    report = {"format": "skelwam-eval", "version": 1, "run": str(Path(cfg.run).resolve()),
              "condition": condition.value, "seed": cfg.seed, "anchor_stride": stride,
              "steps": list(cfg.steps) if cfg.steps else [mcfg.flow.steps_video, mcfg.flow.steps_keypoint,
                                                          mcfg.flow.steps_action],
              "datasets": [{"path": str(s.root.resolve()), "episodes": list(s.episodes),
                            "frame_size": list(s.frame_size)} for s in sources],
              "anchors": len(per_anchor),
              "units": {n: METRICS[n][0] for n in metrics},
              "step_axis": step_axis(mcfg, per_step),
              "metrics": metrics, "per_step": per_step, "per_episode": per_episode, "worst_anchors": worst}
    files = write_report(report, out)
    return EvalResult(metrics, per_step, per_episode, len(per_anchor), seconds, files, worst)


def worst_anchors(per_anchor: list[dict], k: int) -> list[dict]:
    """The ``k`` anchors with the largest mean of the primary metric (ties: earlier first)."""
    if k <= 0:
        return []
    name = primary_metric({n for r in per_anchor for n in r["errors"]})
    scored = [(float(M.nanmean(r["errors"][name])), i) for i, r in enumerate(per_anchor) if name in r["errors"]]
    scored = [s for s in scored if np.isfinite(s[0])]
    scored.sort(key=lambda s: (-s[0], s[1]))
    return [{"dataset": per_anchor[i]["dataset"], "dataset_index": per_anchor[i]["dataset_index"],
             "episode": per_anchor[i]["episode"], "anchor": per_anchor[i]["anchor"], "metric": name, "value": v}
            for v, i in scored[:k]]


def step_axis(mcfg, per_step: dict) -> dict[str, list[int]]:
    """Control steps after the anchor of each per-step entry (actions: j; keypoints: s i; latents: their frame time)."""
    axes = {}
    for n, values in per_step.items():
        if n.startswith("action."):
            axes[n] = list(range(len(values)))
        elif n.startswith("keypoint."):
            axes[n] = [mcfg.clip.stride * i for i in range(len(values))]
        else:
            axes[n] = list(mcfg.latent_frame_times)
    return axes


# ---- files -------------------------------------------------------------------------------------

def _json_safe(x):
    if isinstance(x, float):
        return x if np.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def markdown_report(report: dict) -> str:
    """The headline table (mean [95 % CI] per metric) and the per-episode table."""
    names = list(report["metrics"])
    lines = [f"# Evaluation of {report['run']}", "",
             f"condition `{report['condition']}`, {report['anchors']} anchors (stride {report['anchor_stride']}), "
             f"seed {report['seed']}, sampler steps V/K/A {'/'.join(map(str, report['steps']))}", "",
             "| metric | unit | mean | 95 % CI (bootstrap over episodes) |", "|---|---|---|---|"]
    fmt = lambda v: "n/a" if v is None or not np.isfinite(v) else f"{v:.4g}"
    for n in names:
        m = report["metrics"][n]
        lines.append(f"| {n} | {m['unit']} | {fmt(m['mean'])} | [{fmt(m['ci95'][0])}, {fmt(m['ci95'][1])}] |")
    lines += ["", "| dataset | episode | anchors | " + " | ".join(names) + " |", "|" + "---|" * (3 + len(names))]
    for row in report["per_episode"]:
        lines.append(f"| {Path(row['dataset']).name} | {row['episode']} | {row['anchors']} | "
                     + " | ".join(fmt(row[n]) for n in names) + " |")
    return "\n".join(lines) + "\n"


def plot_report(report: dict, path: Path) -> None:
    """Error vs chunk step (control steps after the anchor), one panel per metric -> PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(report["per_step"])
    cols = min(3, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), dpi=100, squeeze=False)
    for ax, n in zip(axes.flat, names):
        y = np.array([np.nan if v is None else v for v in report["per_step"][n]], float)
        ax.plot(report["step_axis"][n], y, marker="." if len(y) < 20 else None)
        ax.set_title(n, fontsize=9)
        ax.set_xlabel("chunk step (control steps after the anchor)", fontsize=8)
        ax.set_ylabel(report["metrics"][n]["unit"], fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png", metadata={"Software": None})
    plt.close(fig)
    tmp.replace(path)


def write_report(report: dict, out: Path) -> dict[str, object]:
    """``eval.json``, ``eval.md``, ``eval.png`` in ``out``, each written atomically."""
    out.mkdir(parents=True, exist_ok=True)
    report = _json_safe(report)
    atomic_write_text(out / "eval.json", json.dumps(report, indent=2) + "\n")
    atomic_write_text(out / "eval.md", markdown_report(report))
    plot_report(report, out / "eval.png")
    return {"json": out / "eval.json", "md": out / "eval.md", "png": out / "eval.png"}
