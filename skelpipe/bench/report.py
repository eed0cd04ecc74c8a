"""The transfer protocol's results: ``results.json`` (every rollout and open-loop cell),
``table.md`` and ``transfer.png``.

SR and PSR are in percent, pooled over seeds and rollouts; the 95 % interval is a two-level
percentile bootstrap (resample the seeds, then the rollouts of each drawn seed; 2000 draws,
seeded), so both the training seeds and the initial states count. A difference between two
policies (the claim: cotrain - robot only) is bootstrapped the same way over the per-rollout
differences: every policy and seed starts from the same initial states, so rollouts are paired.

The report first checks the preconditions that make the comparison mean something
(:func:`preconditions`), then gives the claim table per variation, the sanity and oracle-keypoint
rows, and the open-loop rows beside their trivial baselines (:mod:`.open_loop`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..dataset.files import atomic_write_text
from .rows import NO_HUMAN, ORACLE_KP, run_name
from .world import EXTRAPOLATION

BOOTSTRAP_DRAWS = 2000
#: precondition bars (docs/benchmark-transfer.md)
ORACLE_BAR, ROBOT_ONLY_BAR, WRONG_GOAL_BAR, ORACLE_KP_BAR = 95.0, 50.0, 10.0, 80.0
LABELS = {"oracle": "scripted oracle (sanity)", "wrong_goal": "wrong-goal oracle (sanity)",
          "replay": "trajectory replay (sanity)", "random": "random actions (sanity)",
          "joint": "robot only (joint)", "cotrain": "cotrain (robot + human 2:1)",
          "cotrain_keypoints": "cotrain w/o overlay (keypoints)", "cotrain_overlay": "cotrain w/o keypoints (overlay)",
          "cotrain_rgb": "cotrain w/o both (rgb)", NO_HUMAN: "cotrain schedule, robot clips only (1:0)",
          "copy": "copy the current state forward (baseline)",
          "mean_demo": "mean robot demo (baseline)", "truth": "recorded future (floor)"}


def label(policy: str) -> str:
    if policy.endswith(ORACLE_KP):
        return f"{LABELS.get(policy[:-len(ORACLE_KP)], policy)}: Action Expert on oracle keypoints"
    if policy.endswith(RECORDED_ROW):
        return f"{LABELS.get(policy[:-len(RECORDED_ROW)], policy)}: Action Expert on the recorded keypoints"
    return LABELS.get(policy, policy)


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
    """{"mean", "ci95", "n"} of a pooled metric (values in [0, 1] -> percent; differences in [-1, 1])."""
    pooled = np.concatenate([np.asarray(v, float) for v in values_per_seed]) if values_per_seed else np.zeros(0)
    if pooled.size == 0:
        return {"mean": None, "ci95": [None, None], "n": 0}
    lo, hi = two_level_ci(values_per_seed)
    return {"mean": 100 * float(pooled.mean()), "ci95": [100 * lo, 100 * hi], "n": int(pooled.size)}


def load_rollouts(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((Path(out) / "rollouts").glob("*.json"))]


def load_open_loop(out: Path) -> dict[str, dict]:
    """run name -> open_loop.json (:func:`open_loop.run_open_loop`)."""
    return {p.parent.name: json.loads(p.read_text()) for p in sorted((Path(out) / "eval").glob("*/open_loop.json"))}


def groups(cfg) -> dict[str, tuple[str, ...]]:
    """Pooled cells: the seen variations, the task-level robot-missing ones, the extrapolation ones."""
    return {"seen": tuple(cfg.seen), "missing": tuple(v for v in cfg.missing if v not in EXTRAPOLATION),
            "extrapolation": tuple(v for v in cfg.missing if v in EXTRAPOLATION)}


def cell_names(cfg) -> dict[str, tuple[tuple[str, str], ...]]:
    """Cell -> its (task, variation) pairs: each variation (pooled over tasks), ``task/variation``
    when there are several tasks, and the groups of :func:`groups` pooled over tasks."""
    cells: dict[str, tuple[tuple[str, str], ...]] = {v: tuple((t, v) for t in cfg.tasks) for v in cfg.variations}
    if len(cfg.tasks) > 1:
        cells.update({f"{t}/{v}": ((t, v),) for t in cfg.tasks for v in cfg.variations})
    cells.update({g: tuple((t, v) for t in cfg.tasks for v in vs) for g, vs in groups(cfg).items() if vs})
    return cells


def per_seed_values(rollouts: list[dict], policy: str, pairs, key: str) -> dict[int, np.ndarray]:
    """seed -> the values of ``key`` over the policy's rollouts in ``pairs``, in (task, variation,
    index) order, so two policies' arrays pair rollout for rollout."""
    out: dict[int, list[tuple]] = {}
    for r in rollouts:
        if r["policy"] == policy and (r["task"], r["variation"]) in pairs:
            out.setdefault(r["seed"], []).extend((r["task"], r["variation"], x["index"], float(x[key]))
                                                 for x in r["rollouts"])
    return {s: np.array([v for *_, v in sorted(rows)]) for s, rows in sorted(out.items())}


REACH_KEYS = ("closest_to_block_m", "closest_to_demo_block_m", "predicted_closest_to_block_m",
              "predicted_closest_to_demo_block_m")


def aggregate(cfg, rollouts: list[dict]) -> dict:
    """policy -> cell -> {"sr", "psr"} (summarise) and the mean reach distances (metres)."""
    table: dict[str, dict] = {}
    for policy in cfg.policies:
        if not any(r["policy"] == policy for r in rollouts):
            continue
        row = {}
        for name, pairs in cell_names(cfg).items():
            cell = {m_out: summarise(list(per_seed_values(rollouts, policy, pairs, m).values()))
                    for m, m_out in (("success", "sr"), ("psr", "psr"))}
            for key in REACH_KEYS:
                vals = [x[key] for r in rollouts if r["policy"] == policy and (r["task"], r["variation"]) in pairs
                        for x in r["rollouts"] if key in x]
                if vals:
                    cell[key] = float(np.mean(vals))
            row[name] = cell
        table[policy] = row
    return table


#: bands of the block's y (metres, rig base frame) for :func:`by_block_position`: thirds of the
#: robot demos' workspace, from its right edge (-y) to its left
def position_bands() -> list[tuple[float, float]]:
    from .world import WORKSPACE_Y

    edges = np.linspace(*WORKSPACE_Y, 4)
    return [(round(float(a), 6), round(float(b), 6)) for a, b in zip(edges[:-1], edges[1:])]


def by_block_position(cfg, rollouts: list[dict]) -> dict:
    """policy -> [{"y_m": [lo, hi], "successes", "rollouts", "far"}] over the seen variations' rollouts
    (every seed), by where the block starts: where in the workspace a policy fails ("far": the
    hand root never came within 7 cm of the block)."""
    bands = position_bands()
    out: dict[str, list[dict]] = {}
    for policy in cfg.policies:
        rows = [x for r in rollouts if r["policy"] == policy and r["variation"] in cfg.seen for x in r["rollouts"]]
        if not rows:
            continue
        cells = []
        for k, (lo, hi) in enumerate(bands):
            last = k == len(bands) - 1
            inside = [x for x in rows if lo <= x["block_start_xyz"][1] < hi or last and x["block_start_xyz"][1] == hi]
            cells.append({"y_m": [lo, hi], "successes": sum(bool(x["success"]) for x in inside),
                          "rollouts": len(inside), "far": sum(x.get("closest_to_block_m", 0.0) > 0.07 for x in inside)})
        out[policy] = cells
    return out


def paired_differences(cfg, rollouts: list[dict], base: str = "joint") -> dict:
    """variant -> cell -> SR difference (variant - ``base``, percentage points) with the paired
    two-level bootstrap interval, for every learned variant but ``base``."""
    out: dict[str, dict] = {}
    for variant in cfg.variants:
        if variant == base:
            continue
        row = {}
        for name, pairs in cell_names(cfg).items():
            a = per_seed_values(rollouts, base, pairs, "success")
            b = per_seed_values(rollouts, variant, pairs, "success")
            seeds = sorted(set(a) & set(b))
            if seeds and all(len(a[s]) == len(b[s]) for s in seeds):
                row[name] = summarise([b[s] - a[s] for s in seeds])
        out[variant] = row
    return out


#: row suffix of a run's Action Expert on the recorded future keypoints (open loop)
RECORDED_ROW = "_on_recorded_keypoints"


def open_loop_table(cfg, open_loop: dict[str, dict]) -> dict:
    """row -> variation -> metric -> {"mean", "per_seed"}: each variant's model (mean over seeds),
    ``<variant>_on_recorded_keypoints`` (its Action Expert on the recorded keypoints) and the
    run-independent baselines ``copy``, ``mean_demo`` and ``truth`` (from the first run)."""
    from .open_loop import RECORDED_KP
    out: dict[str, dict] = {}
    for variant in cfg.variants:
        runs = [r for r in (open_loop.get(run_name(variant, s)) for s in range(cfg.seeds)) if r]
        for row, predictor in ((variant, "model"), (variant + RECORDED_ROW, RECORDED_KP)):
            for var in cfg.variations:
                for metric in sorted({m for r in runs for m in r["variations"].get(var, {})}):
                    vals = [r["variations"][var][metric][predictor] for r in runs
                            if predictor in r["variations"].get(var, {}).get(metric, {})]
                    if vals:
                        out.setdefault(row, {}).setdefault(var, {})[metric] = {"mean": float(np.mean(vals)),
                                                                               "per_seed": vals}
    first = next((r for r in open_loop.values()), None)
    for name in ("copy", "mean_demo", "truth"):
        for var, metrics in (first or {}).get("variations", {}).items():
            for metric, vals in metrics.items():
                if name in vals:
                    out.setdefault(name, {}).setdefault(var, {})[metric] = {"mean": vals[name]}
    return out


def preconditions(cfg, table: dict, open_loop: dict) -> list[dict]:
    """The checks that make the claim table mean something (docs/benchmark-transfer.md): each
    {"check", "value", "bar", "ok"} (value / bar in % or px)."""
    rows: list[dict] = []

    def sr(policy, cell):
        c = table.get(policy, {}).get(cell)
        return None if c is None else c["sr"]["mean"]

    def add(check, value, bar, ok):
        rows.append({"check": check, "value": value, "bar": bar, "ok": bool(ok) if value is not None else False})

    worst = min((sr("oracle", v) for v in cfg.variations if sr("oracle", v) is not None), default=None)
    add("scripted oracle SR on every variation", worst, f">= {ORACLE_BAR:g}", worst is not None and worst >= ORACLE_BAR)
    seen = sr("joint", "seen")
    add("robot only SR on the seen variations", seen, f">= {ROBOT_ONLY_BAR:g}",
        seen is not None and seen >= ROBOT_ONLY_BAR)
    for var in groups(cfg)["missing"]:
        for policy in ("wrong_goal", "replay"):
            v = sr(policy, var)
            add(f"{policy.replace('_', '-')} SR on {var} (robot-missing only if low)", v, f"<= {WRONG_GOAL_BAR:g}",
                v is not None and v <= WRONG_GOAL_BAR)
        for variant in ("joint", "cotrain"):
            v = sr(variant + ORACLE_KP, var)
            if v is not None:
                add(f"{variant} Action Expert on oracle keypoints, SR on {var}", v, f">= {ORACLE_KP_BAR:g}",
                    v >= ORACLE_KP_BAR)
    ol = open_loop_table(cfg, open_loop)
    for axis in ("u", "v"):
        model = np.mean([ol.get("joint", {}).get(v, {}).get(f"keypoint.{axis}", {}).get("mean", np.nan)
                         for v in cfg.seen])
        copy = np.mean([ol.get("copy", {}).get(v, {}).get(f"keypoint.{axis}", {}).get("mean", np.nan) for v in cfg.seen])
        if np.isfinite(model) and np.isfinite(copy):
            add(f"robot only open-loop acting-hand keypoint error, {axis} (px), seen held-out demos, "
                f"below copy-forward ({copy:.1f} px)", float(model), f"< {copy:.1f}", model < copy)
    return rows


def robot_missing(cfg, table: dict) -> dict[str, bool]:
    """variation -> whether it counts as robot-missing: wrong-goal oracle and replay both <= the bar."""
    out = {}
    for var in groups(cfg)["missing"]:
        vals = [table.get(p, {}).get(var, {}).get("sr", {}).get("mean") for p in ("wrong_goal", "replay")]
        out[var] = all(v is not None and v <= WRONG_GOAL_BAR for v in vals)
    return out


# ---- markdown ----------------------------------------------------------------------------------

def _fmt(cell: dict | None, digits: int = 0) -> str:
    if not cell or cell.get("mean") is None:
        return "—"
    lo, hi = cell["ci95"]
    return f"{cell['mean']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _num(x, digits: int = 1, scale: float = 1.0) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{scale * x:.{digits}f}"


def markdown_table(cfg, results: dict) -> str:
    """Preconditions, the claim table, the paired differences, every policy per variation, the
    open-loop rows with their baselines, the goal errors and the probe."""
    table, diffs, ol = results["table"], results["differences"], results["open_loop_table"]
    cols = [c for c in list(cfg.variations) + ["missing"] if c in next(iter(table.values()), {})]
    head = lambda first: [f"| {first} | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    missing_note = ", ".join(f"{v}: {'yes' if ok else '**no**'}" for v, ok in results["robot_missing"].items())
    lines = ["Preconditions (each must hold for the claim below to mean anything):", "",
             "| check | value | bar | holds |", "|---|---|---|---|"]
    for p in results["preconditions"]:
        lines.append(f"| {p['check']} | {_num(p['value'])} | {p['bar']} | {'yes' if p['ok'] else '**no**'} |")
    lines += ["", f"Robot-missing (wrong-goal oracle and blind replay both <= {WRONG_GOAL_BAR:g} % SR): {missing_note}. "
              f"`missing` pools {', '.join(groups(cfg)['missing'])}; "
              f"{', '.join(groups(cfg)['extrapolation']) or 'no variation'} is extrapolation (the block outside the "
              "robot workspace), reported apart.", "",
              "SR % [95 % CI] (PSR %) per variation:", ""] + head("policy")
    for policy, row in table.items():
        lines.append(f"| {label(policy)} | " + " | ".join(
            f"{_fmt(row[c]['sr'])} ({_num(row[c]['psr']['mean'], 0)})" for c in cols) + " |")
    for base, title, rows in (("joint", "robot only", diffs),
                              (NO_HUMAN, "the cotrain schedule without human clips, i.e. what the human clips "
                                         "alone change", results.get("differences_to_no_human") or {})):
        if rows:
            lines += ["", f"SR difference to {title} (percentage points, paired over seeds and initial states, "
                      "95 % CI):", ""] + head("variant")
            for variant, row in rows.items():
                lines.append(f"| {label(variant)} - {label(base)} | " + " | ".join(_fmt(row.get(c)) for c in cols)
                             + " |")
    metrics = [("keypoint.u", "acting-hand keypoint u error (px)", 1.0), ("keypoint.v", "v (px)", 1.0),
               ("keypoint.d", "d (mm)", 1.0), ("action.ee_position", "acting-arm action error (mm)", 1.0),
               ("video.latent_mse", "video latent MSE", 1.0)]
    rows_ol = [p for v in cfg.variants for p in (v, v + RECORDED_ROW) if p in ol] + \
        [p for p in ("copy", "mean_demo") if p in ol]
    for metric, title, scale in metrics:
        if not any(metric in ol[p].get(v, {}) for p in rows_ol for v in cfg.variations):
            continue
        lines += ["", f"Open loop on the held-out robot demos: {title}, mean over episodes (and seeds):", "",
                  "| predictor | " + " | ".join(cfg.variations) + " |", "|---|" + "---|" * len(cfg.variations)]
        for p in rows_ol:
            vals = [ol[p].get(v, {}).get(metric, {}).get("mean") for v in cfg.variations]
            if any(x is not None for x in vals):
                lines.append(f"| {label(p)} | " + " | ".join(_num(x, 3 if 'latent' in metric else 1, scale)
                                                             for x in vals) + " |")
    positions = results.get("by_block_position") or {}
    if positions:
        bands = next(iter(positions.values()))
        lines += ["", "Seen variations by where the block starts (y in the rig base frame, thirds of the robot "
                  "workspace from its right edge): successes / rollouts over every seed (and how many ended with "
                  "the hand never within 7 cm of the block):", "",
                  "| policy | " + " | ".join(f"y {100 * b['y_m'][0]:.0f} to {100 * b['y_m'][1]:.0f} cm"
                                             for b in bands) + " |", "|---|" + "---|" * len(bands)]
        for policy, cells in positions.items():
            lines.append(f"| {label(policy)} | " + " | ".join(f"{c['successes']}/{c['rollouts']} ({c['far']} far)"
                                                            for c in cells) + " |")
    goal_rows = [p for p in list(cfg.variants) + ["copy", "mean_demo", "truth"] if p in ol]
    for event in ("grasp", "place"):
        key = f"goal.{event}"
        if not any(f"{key}.true" in ol[p].get(v, {}) for p in goal_rows for v in cfg.variations):
            continue
        lines += ["", f"Goal error at the scripted {event} (cm): the predicted grasp point against the true goal / "
                  "against the goal the robot demos would have had (they are the same where the variation does not "
                  f"move the {event} goal):", "",
                  "| predictor | " + " | ".join(cfg.variations) + " |", "|---|" + "---|" * len(cfg.variations)]
        for p in goal_rows:
            cells = []
            for v in cfg.variations:
                t, d = (ol[p].get(v, {}).get(f"{key}.{k}", {}).get("mean") for k in ("true", "demo"))
                cells.append("—" if t is None else f"{100 * t:.1f} / {100 * d:.1f}")
            lines.append(f"| {label(p)} | " + " | ".join(cells) + " |")
    probe = results.get("probe")
    if probe:
        lines += ["", f"Block-position probe (ridge regression from the anchor latent, {probe['overlay']['train_scenes']} "
                  f"training / {probe['overlay']['test_scenes']} test workspace scenes; the block spans "
                  f"{probe['block_px_in_preset_frames']:.1f} px of the preset's frames):", "",
                  "| video | probe error (cm) | p90 (cm) | mean-position baseline (cm) |", "|---|---|---|---|"]
        for f in ("overlay", "rgb"):
            if f in probe:
                q = probe[f]
                lines.append(f"| {f} | {100 * q['probe_m']:.2f} | {100 * q['probe_p90_m']:.2f} | "
                             f"{100 * q['mean_baseline_m']:.2f} |")
    return "\n".join(lines) + "\n"


def plot(cfg, results: dict, path: Path) -> None:
    """SR per variation for the learned variants (and the oracle-keypoint rows), with the 95 %
    intervals -> PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = results["table"]
    policies = [p for p in table if p not in ("oracle", "random")]
    cols = [c for c in list(cfg.variations) if c in table[policies[0]]]
    x = np.arange(len(cols))
    width = 0.8 / max(1, len(policies))
    fig, ax = plt.subplots(figsize=(12, 4.2), dpi=100)
    for k, p in enumerate(policies):
        cells = [table[p][c]["sr"] for c in cols]
        mean = np.array([c["mean"] for c in cells], float)
        err = np.array([[c["mean"] - c["ci95"][0], c["ci95"][1] - c["mean"]] for c in cells], float).T
        ax.bar(x + (k - (len(policies) - 1) / 2) * width, mean, width, yerr=err, capsize=2, label=label(p))
    ax.set_xticks(x, cols)
    ax.set_ylim(0, 105)
    ax.set_ylabel("SR (%)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(f"transfer benchmark: {', '.join(cfg.tasks)}; {cfg.seeds} seed(s) x {cfg.rollouts} rollouts "
                 "per variation", fontsize=10)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png", metadata={"Software": None})
    plt.close(fig)
    tmp.replace(path)


def write_report(cfg, timings: dict, invocations: int = 1) -> dict:
    """results.json (config, timings: seconds per step summed over the ``invocations`` that ran the
    protocol, preconditions, tables, every rollout), table.md and transfer.png in cfg.out."""
    out = Path(cfg.out)
    rollouts = load_rollouts(out)
    open_loop = load_open_loop(out)
    table = aggregate(cfg, rollouts)
    probe_path = out / "probe.json"
    results = {"format": "skelpipe-transfer", "version": 3, "config": cfg.to_json(), "timings_s": timings,
               "invocations": invocations,
               "preconditions": preconditions(cfg, table, open_loop), "robot_missing": robot_missing(cfg, table),
               "table": table, "differences": paired_differences(cfg, rollouts),
               "differences_to_no_human": paired_differences(cfg, rollouts, NO_HUMAN) if NO_HUMAN in cfg.variants
               else {},
               "by_block_position": by_block_position(cfg, rollouts),
               "open_loop_table": open_loop_table(cfg, open_loop), "open_loop": open_loop,
               "probe": json.loads(probe_path.read_text()) if probe_path.is_file() else None,
               "rollouts": rollouts}
    atomic_write_text(out / "results.json", json.dumps(results, indent=1) + "\n")
    atomic_write_text(out / "table.md", markdown_table(cfg, results))
    plot(cfg, results, out / "transfer.png")
    return results


__all__ = ["two_level_ci", "summarise", "aggregate", "paired_differences", "preconditions", "robot_missing",
           "markdown_table", "write_report", "label", "LABELS", "by_block_position"]
