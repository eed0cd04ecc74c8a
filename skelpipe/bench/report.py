"""The transfer protocol's results: ``results.json`` (every rollout), ``table.md`` (rows = policies,
columns = seen / robot-missing variations x SR / PSR / action error) and ``transfer.png``.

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


def load_open_loop(out: Path) -> dict[tuple[str, str], dict]:
    """(run name, variation) -> eval.json metrics."""
    found = {}
    for p in sorted((Path(out) / "eval").glob("*/*/eval.json")):
        found[(p.parent.parent.name, p.parent.name)] = json.loads(p.read_text())["metrics"]
    return found


def aggregate(cfg, rollouts: list[dict], open_loop: dict) -> dict:
    """Per policy: per variation and per group (seen / missing) SR, PSR, action error, keypoint error."""
    from skelwam_model.inference.metrics import bootstrap_ci

    from .protocol import SANITY

    groups = {"seen": tuple(cfg.seen), "missing": tuple(cfg.missing)}
    table: dict[str, dict] = {}
    for policy in list(SANITY) + list(cfg.variants):
        mine = [r for r in rollouts if r["policy"] == policy]
        if not mine:
            continue
        row: dict = {"variations": {}, "groups": {}}
        cells = {**{v: (v,) for v in cfg.variations}, **groups}
        for name, variations in cells.items():
            seeds = sorted({r["seed"] for r in mine})
            succ = [np.array([x["success"] for r in mine if r["seed"] == s and r["variation"] in variations
                              for x in r["rollouts"]], float) for s in seeds]
            psr = [np.array([x["psr"] for r in mine if r["seed"] == s and r["variation"] in variations
                             for x in r["rollouts"]], float) for s in seeds]
            cell = {"sr": summarise(succ), "psr": summarise(psr)}
            for key in ("closest_to_block_m", "closest_to_centre_region_m", "predicted_closest_to_block_m",
                        "predicted_closest_to_centre_region_m"):
                vals = [x[key] for r in mine if r["variation"] in variations for x in r["rollouts"] if key in x]
                if vals:
                    cell[key] = float(np.mean(vals))
            if policy not in SANITY:
                for metric, key in (("action.ee_position", "action_error_mm"), ("keypoint.u", "keypoint_u_px"),
                                    ("keypoint.v", "keypoint_v_px")):
                    vals = [np.mean([open_loop[(f"{policy}-s{s}", v)][metric]["mean"] for v in variations])
                            for s in seeds if all((f"{policy}-s{s}", v) in open_loop
                                                  and metric in open_loop[(f"{policy}-s{s}", v)] for v in variations)]
                    if vals:
                        cell[key] = {"mean": float(np.mean(vals)), "ci95": list(bootstrap_ci(np.array(vals), 0)),
                                     "per_seed": [float(x) for x in vals]}
            (row["groups"] if name in groups else row["variations"])[name] = cell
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
    """The paper-shaped table, then the per-variation SR table."""
    seen, missing = ", ".join(cfg.seen), ", ".join(cfg.missing)
    lines = [f"| policy | SR seen ({seen}) | PSR seen | action err seen (mm) | SR robot-missing ({missing}) "
             "| PSR robot-missing | action err robot-missing (mm) |", "|---|---|---|---|---|---|---|"]
    for policy, row in table.items():
        g = row["groups"]
        lines.append(f"| {LABELS.get(policy, policy)} | {_fmt(g['seen']['sr'])} | {_fmt(g['seen']['psr'])} | "
                     f"{_fmt(g['seen'].get('action_error_mm'), 1)} | {_fmt(g['missing']['sr'])} | "
                     f"{_fmt(g['missing']['psr'])} | {_fmt(g['missing'].get('action_error_mm'), 1)} |")
    lines += ["", "Per variation, SR % [95 % CI] (PSR %):", "",
              "| policy | " + " | ".join(cfg.variations) + " |", "|---|" + "---|" * len(cfg.variations)]
    for policy, row in table.items():
        v = row["variations"]
        lines.append(f"| {LABELS.get(policy, policy)} | " + " | ".join(
            f"{_fmt(v[n]['sr'])} ({v[n]['psr']['mean']:.0f})" for n in cfg.variations) + " |")
    if all("closest_to_block_m" in r["groups"]["missing"] for r in table.values()):
        lines += ["", "Where the hand went on the robot-missing variations: mean closest approach (cm, x-y of the "
                  "hand root) to the block, and to where the block sits in the robot demos (centre region):", "",
                  "| policy | to the block | to the centre region |", "|---|---|---|"]
        for p, r in table.items():
            m = r["groups"]["missing"]
            lines.append(f"| {LABELS.get(p, p)} | {100 * m['closest_to_block_m']:.1f} | "
                         f"{100 * m['closest_to_centre_region_m']:.1f} |")
    pred = [(p, r["groups"]) for p, r in table.items() if "predicted_closest_to_block_m" in r["groups"]["missing"]]
    if pred:
        lines += ["", "Where the predicted keypoints sent the hand (closed loop, every sampled chunk): mean closest "
                  "approach (cm, 3-D from the predicted u, v, d) of the predicted grasp centre to the block and to the centre-region place:", "",
                  "| policy | seen: to block | seen: to centre place | robot-missing: to block | "
                  "robot-missing: to centre place |", "|---|---|---|---|---|"]
        for p, g in pred:
            s, m = g["seen"], g["missing"]
            lines.append(f"| {LABELS.get(p, p)} | {100 * s['predicted_closest_to_block_m']:.1f} | "
                         f"{100 * s['predicted_closest_to_centre_region_m']:.1f} | "
                         f"{100 * m['predicted_closest_to_block_m']:.1f} | "
                         f"{100 * m['predicted_closest_to_centre_region_m']:.1f} |")
    kp = [(p, r) for p, r in table.items() if "keypoint_u_px" in r["groups"]["missing"]]
    if kp:
        lines += ["", "Open-loop keypoint error on the held-out demos (u / v, px of 640 x 480):", "",
                  "| policy | seen | robot-missing |", "|---|---|---|"]
        for p, r in kp:
            s, m = r["groups"]["seen"], r["groups"]["missing"]
            lines.append(f"| {LABELS.get(p, p)} | {s['keypoint_u_px']['mean']:.1f} / {s['keypoint_v_px']['mean']:.1f} | "
                         f"{m['keypoint_u_px']['mean']:.1f} / {m['keypoint_v_px']['mean']:.1f} |")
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
            cells = [table[p]["groups"][group][metric] for p in policies]
            mean = np.array([c["mean"] for c in cells], float)
            err = np.array([[c["mean"] - c["ci95"][0], c["ci95"][1] - c["mean"]] for c in cells], float).T
            ax.bar(x + (k - 0.5) * 0.38, mean, 0.38, yerr=err, capsize=3, color=colour,
                   label=f"{group} ({', '.join(getattr(cfg, group))})")
        ax.set_xticks(x, policies, rotation=30, ha="right", fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_ylabel(f"{metric.upper()} (%)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"transfer benchmark: {cfg.task}, {cfg.seeds} seed(s) x {cfg.rollouts} rollouts per variation",
                 fontsize=10)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png", metadata={"Software": None})
    plt.close(fig)
    tmp.replace(path)


def write_report(cfg, timings: dict) -> dict:
    """results.json (config, timings, table, every rollout), table.md and transfer.png in cfg.out."""
    out = Path(cfg.out)
    rollouts = load_rollouts(out)
    open_loop = load_open_loop(out)
    table = aggregate(cfg, rollouts, open_loop)
    results = {"format": "skelpipe-transfer", "version": 1, "config": cfg.to_json(), "timings_s": timings,
               "table": table, "open_loop": {f"{r}/{v}": m for (r, v), m in open_loop.items()},
               "rollouts": rollouts}
    atomic_write_text(out / "results.json", json.dumps(results, indent=1) + "\n")
    atomic_write_text(out / "table.md", markdown_table(cfg, table))
    plot(cfg, table, out / "transfer.png")
    return results
