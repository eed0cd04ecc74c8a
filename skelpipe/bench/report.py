"""The transfer protocol's results: ``results.json`` (every rollout), ``table.md`` (rows = policies,
columns = seen / robot-missing variations x SR / PSR / action error, pooled over tasks, then per
task and variation) and ``transfer.png``.

SR and PSR are in percent, pooled over seeds and rollouts; the 95 % interval is a two-level
percentile bootstrap (resample the seeds, then the rollouts of each drawn seed; 2000 draws,
seeded), so both the training seeds and the initial states count. Action error is the open-loop
``skelpipe evaluate`` end-effector position error (mm) on the held-out robot demos, mean over
seeds with a bootstrap interval over seeds.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..dataset.work import atomic_write_text

BOOTSTRAP_DRAWS = 2000


def two_level_ci(per_seed: list[np.ndarray], seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap of the pooled mean: seeds resampled, then values within each seed.
    per_seed: one (n_i,) array per seed. Returns (lo, hi); one value gives a zero-width interval."""
    arrays = [np.asarray(a, float) for a in per_seed if len(a)]
    if not arrays:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    means = np.empty(BOOTSTRAP_DRAWS)
    for b in range(BOOTSTRAP_DRAWS):
        picks = rng.integers(0, len(arrays), len(arrays))
        means[b] = np.concatenate([arrays[p][rng.integers(0, len(arrays[p]), len(arrays[p]))] for p in picks]).mean()
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))


def summarise(values_per_seed: list[np.ndarray]) -> dict:
    """{"mean", "ci95", "n"} of a pooled metric (values in [0, 1] -> percent)."""
    pooled = np.concatenate([np.asarray(v, float) for v in values_per_seed]) if values_per_seed else np.zeros(0)
    if pooled.size == 0:
        return {"mean": None, "ci95": [None, None], "n": 0}
    lo, hi = two_level_ci(values_per_seed)
    return {"mean": 100 * float(pooled.mean()), "ci95": [100 * lo, 100 * hi], "n": int(pooled.size)}


def load_rollouts(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((Path(out) / "rollouts").glob("*.json"))]


def load_open_loop(out: Path) -> dict[str, dict]:
    """run name -> eval.json (``skelpipe evaluate`` of the run on every held-out demo)."""
    return {p.parent.name: json.loads(p.read_text()) for p in sorted((Path(out) / "eval").glob("*/eval.json"))}


#: open-loop metric (evaluate's name) -> the table's key
OPEN_LOOP_METRICS = (("action.ee_position", "action_error_mm"), ("keypoint.u", "keypoint_u_px"),
                     ("keypoint.v", "keypoint_v_px"))
#: closed-loop per-rollout distances averaged into each cell (metres)
REACH_KEYS = ("closest_to_block_m", "closest_to_centre_region_m", "predicted_closest_to_block_m",
              "predicted_closest_to_centre_region_m")
#: variations that move the block out of the robot demos' region ("where the hand went")
MOVED_BLOCK = ("left", "right")


def cell_names(cfg) -> dict[str, tuple[tuple[str, str], ...]]:
    """Table cell -> its (task, variation) pairs: ``task/variation`` for each pair, ``task/seen``
    and ``task/missing`` per task, ``seen`` / ``missing`` pooled over tasks, and ``moved_block``
    (the robot-missing variations that move the block out of the demos' region)."""
    cells: dict[str, tuple[tuple[str, str], ...]] = {}
    for t in cfg.tasks:
        for v in cfg.variations:
            cells[f"{t}/{v}"] = ((t, v),)
        for group in ("seen", "missing"):
            cells[f"{t}/{group}"] = tuple((t, v) for v in getattr(cfg, group))
    for group in ("seen", "missing"):
        cells[group] = tuple((t, v) for t in cfg.tasks for v in getattr(cfg, group))
    cells["moved_block"] = tuple((t, v) for t in cfg.tasks for v in cfg.missing if v in MOVED_BLOCK)
    return cells


def aggregate(cfg, rollouts: list[dict], open_loop: dict, heldout: dict[tuple[str, str], list[int]]) -> dict:
    """Per policy and cell (:func:`cell_names`): SR, PSR, mean reach distances, and for learned runs
    the open-loop action and keypoint errors (mean over the cell's held-out episodes per seed, then
    mean over seeds with a bootstrap interval over seeds). heldout: (task, variation) -> held-out
    episode indices."""
    from skelwam_model.inference.metrics import bootstrap_ci

    from .protocol import SANITY

    table: dict[str, dict] = {}
    for policy in list(SANITY) + list(cfg.variants):
        mine = [r for r in rollouts if r["policy"] == policy]
        if not mine:
            continue
        seeds = sorted({r["seed"] for r in mine})
        row: dict = {}
        for name, pairs in cell_names(cfg).items():
            if not pairs:
                continue
            picked = [(r["seed"], x) for r in mine if (r["task"], r["variation"]) in pairs for x in r["rollouts"]]
            cell = {m: summarise([np.array([x[m] for s2, x in picked if s2 == s], float) for s in seeds])
                    for m in ("success", "psr")}
            cell["sr"] = cell.pop("success")
            for key in REACH_KEYS:
                vals = [x[key] for _, x in picked if key in x]
                if vals:
                    cell[key] = float(np.mean(vals))
            episodes = {e for p in pairs for e in heldout.get(p, ())}
            for metric, key in OPEN_LOOP_METRICS if policy not in SANITY else ():
                per_seed = []
                for s in seeds:
                    rows = [e for e in open_loop.get(f"{policy}-s{s}", {}).get("per_episode", [])
                            if e["episode"] in episodes and metric in e]
                    if rows:
                        per_seed.append(float(np.nanmean([e[metric] for e in rows])))
                if per_seed:
                    cell[key] = {"mean": float(np.mean(per_seed)), "ci95": list(bootstrap_ci(np.array(per_seed), 0)),
                                 "per_seed": per_seed}
            row[name] = cell
        table[policy] = row
    return table


def _fmt(cell: dict | None, digits: int = 0) -> str:
    if not cell or cell.get("mean") is None:
        return "—"
    lo, hi = cell["ci95"]
    return f"{cell['mean']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


LABELS = {"oracle": "scripted oracle (sanity)", "replay": "trajectory replay (sanity)",
          "random": "random actions (sanity)", "joint": "robot only (joint)", "cotrain": "cotrain (robot + human 2:1)",
          "cotrain_keypoints": "cotrain w/o overlay (keypoints)", "cotrain_overlay": "cotrain w/o keypoints (overlay)",
          "cotrain_rgb": "cotrain w/o both (rgb)"}


def markdown_table(cfg, table: dict) -> str:
    """The paper-shaped table (pooled over tasks), then per task: SR (PSR) per variation; then
    where the executed hand and the predicted keypoints went, and the open-loop keypoint errors."""
    seen, missing = ", ".join(cfg.seen), ", ".join(cfg.missing)
    label = lambda p: LABELS.get(p, p)  # noqa: E731
    lines = [f"| policy | SR seen ({seen}) | PSR seen | action err seen (mm) | SR robot-missing ({missing}) "
             "| PSR robot-missing | action err robot-missing (mm) |", "|---|---|---|---|---|---|---|"]
    for policy, row in table.items():
        a, b = row["seen"], row["missing"]
        lines.append(f"| {label(policy)} | {_fmt(a['sr'])} | {_fmt(a['psr'])} | {_fmt(a.get('action_error_mm'), 1)} | "
                     f"{_fmt(b['sr'])} | {_fmt(b['psr'])} | {_fmt(b.get('action_error_mm'), 1)} |")
    for task in cfg.tasks:
        lines += ["", f"`{task}`, per variation, SR % [95 % CI] (PSR %); seen: {seen}:", "",
                  "| policy | " + " | ".join(cfg.variations) + " | action err seen / missing (mm) |",
                  "|---|" + "---|" * (len(cfg.variations) + 1)]
        for policy, row in table.items():
            err = " / ".join(_fmt(row[f"{task}/{g}"].get("action_error_mm"), 1) for g in ("seen", "missing"))
            lines.append(f"| {label(policy)} | " + " | ".join(
                f"{_fmt(row[f'{task}/{v}']['sr'])} ({row[f'{task}/{v}']['psr']['mean']:.0f})"
                for v in cfg.variations) + f" | {err} |")
    moved = [v for v in cfg.missing if v in MOVED_BLOCK]
    if moved and all("closest_to_block_m" in r.get("moved_block", {}) for r in table.values()):
        lines += ["", f"Where the hand went where the block moved out of the demos' region ({', '.join(moved)}, "
                  "every task): mean closest approach (cm, x-y of the hand root) to the block, and to where the "
                  "block sits in the robot demos (centre region):", "",
                  "| policy | to the block | to the centre region |", "|---|---|---|"]
        for p, r in table.items():
            m = r["moved_block"]
            lines.append(f"| {label(p)} | {100 * m['closest_to_block_m']:.1f} | "
                         f"{100 * m['closest_to_centre_region_m']:.1f} |")
        pred = [(p, r) for p, r in table.items() if "predicted_closest_to_block_m" in r["moved_block"]]
        if pred:
            lines += ["", "Where the predicted keypoints sent the hand (closed loop, every sampled chunk): mean "
                      "closest approach (cm, 3-D from the predicted u, v, d) of the predicted grasp centre to the "
                      f"block and to the centre-region place; seen vs block moved ({', '.join(moved)}):", "",
                      "| policy | seen: to block | seen: to centre place | block moved: to block | "
                      "block moved: to centre place |", "|---|---|---|---|---|"]
            for p, r in pred:
                a, b = r["seen"], r["moved_block"]
                lines.append(f"| {label(p)} | {100 * a['predicted_closest_to_block_m']:.1f} | "
                             f"{100 * a['predicted_closest_to_centre_region_m']:.1f} | "
                             f"{100 * b['predicted_closest_to_block_m']:.1f} | "
                             f"{100 * b['predicted_closest_to_centre_region_m']:.1f} |")
    kp = [(p, r) for p, r in table.items() if "keypoint_u_px" in r["missing"]]
    if kp:
        lines += ["", "Open-loop keypoint error on the held-out demos (u / v, px of 640 x 480):", "",
                  "| policy | seen | robot-missing |", "|---|---|---|"]
        for p, r in kp:
            a, b = r["seen"], r["missing"]
            lines.append(f"| {label(p)} | {a['keypoint_u_px']['mean']:.1f} / {a['keypoint_v_px']['mean']:.1f} | "
                         f"{b['keypoint_u_px']['mean']:.1f} / {b['keypoint_v_px']['mean']:.1f} |")
    return "\n".join(lines) + "\n"


def plot(cfg, table: dict, path: Path) -> None:
    """SR and PSR per policy, seen vs robot-missing, with the 95 % intervals -> PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = list(table)
    x = np.arange(len(policies))
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), dpi=100)
    for ax, metric in zip(axes, ("sr", "psr")):
        for k, (group, colour) in enumerate((("seen", "#4c72b0"), ("missing", "#dd8452"))):
            cells = [table[p][group][metric] for p in policies]
            mean = np.array([c["mean"] for c in cells], float)
            err = np.array([[c["mean"] - c["ci95"][0], c["ci95"][1] - c["mean"]] for c in cells], float).T
            ax.bar(x + (k - 0.5) * 0.38, mean, 0.38, yerr=err, capsize=3, color=colour,
                   label=f"{group} ({', '.join(getattr(cfg, group))})")
        ax.set_xticks(x, policies, rotation=30, ha="right", fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_ylabel(f"{metric.upper()} (%)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"transfer benchmark: {', '.join(cfg.tasks)}; {cfg.seeds} seed(s) x {cfg.rollouts} rollouts per "
                 "task and variation",
                 fontsize=10)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png", metadata={"Software": None})
    plt.close(fig)
    tmp.replace(path)


def write_report(cfg, timings: dict) -> dict:
    """results.json (config, timings, table, every rollout), table.md and transfer.png in cfg.out."""
    from .protocol import heldout_episodes

    out = Path(cfg.out)
    rollouts = load_rollouts(out)
    open_loop = load_open_loop(out)
    heldout = heldout_episodes(out / "heldout" / "datasets" / "robot")
    table = aggregate(cfg, rollouts, open_loop, heldout)
    results = {"format": "skelpipe-transfer", "version": 2, "config": cfg.to_json(), "timings_s": timings,
               "table": table, "open_loop": {run: e["metrics"] for run, e in open_loop.items()},
               "heldout_episodes": {f"{t}/{v}": eps for (t, v), eps in heldout.items()},
               "rollouts": rollouts}
    atomic_write_text(out / "results.json", json.dumps(results, indent=1) + "\n")
    atomic_write_text(out / "table.md", markdown_table(cfg, table))
    plot(cfg, table, out / "transfer.png")
    return results
