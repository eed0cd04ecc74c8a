"""The human-to-robot transfer benchmark (``skelpipe bench transfer``), timed, into docs/benchmarks.md.

Runs the protocol (or, with ``--from OUT``, reads a finished or partial ``OUT``), then replaces the
``transfer`` section of docs/benchmarks.md with the machine, seeds, settings, wall time per step,
the paper-shaped table, the plot (copied to docs/img/transfer.png) and a reading computed from the
numbers (which differences have non-overlapping 95 % intervals).

Usage: ``python benchmarks/transfer.py [--out DIR] [--seeds 3] [--smoke] [--from OUT] [--no-write]``
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import machine, write_section  # noqa: E402  (benchmarks/common.py)
from skelpipe.bench.protocol import TransferConfig, run  # noqa: E402
from skelpipe.bench.report import LABELS, markdown_table  # noqa: E402


def _overlap(a: dict, b: dict) -> bool:
    return not (a["ci95"][1] < b["ci95"][0] or b["ci95"][1] < a["ci95"][0])


def reading(cfg: TransferConfig, table: dict) -> list[str]:
    """Plain statements derived from the table (no interpretation beyond the intervals)."""
    lines = []
    g = lambda p, grp, m: table[p][grp][m]  # noqa: E731
    if "oracle" in table:
        ok = all(g("oracle", grp, "sr")["mean"] >= 95 for grp in ("seen", "missing"))
        lines.append(f"- Scripted oracle: SR {g('oracle', 'seen', 'sr')['mean']:.0f} % seen / "
                     f"{g('oracle', 'missing', 'sr')['mean']:.0f} % robot-missing: "
                     + ("the task is solvable in the simulator." if ok else "**below 95 %: the task is broken.**"))
    if "replay" in table:
        lines.append(f"- Trajectory replay (ignores the observation): {g('replay', 'seen', 'sr')['mean']:.0f} % seen, "
                     f"{g('replay', 'missing', 'sr')['mean']:.0f} % robot-missing.")
    if "joint" in table:
        sr = g("joint", "seen", "sr")
        lines.append(f"- Robot only on the robot-covered variations: SR {sr['mean']:.0f} % "
                     f"[{sr['ci95'][0]:.0f}, {sr['ci95'][1]:.0f}] "
                     + ("(meets the >= 50 % bar)." if sr["mean"] >= 50 else
                        "(**below the 50 % bar: the models are too small or trained too briefly for the "
                        "comparison below to mean much**)."))
    if "joint" in table and "cotrain" in table:
        a, b = g("joint", "missing", "sr"), g("cotrain", "missing", "sr")
        verdict = "intervals overlap: no difference shown" if _overlap(a, b) else (
            "cotraining is higher" if b["mean"] > a["mean"] else "cotraining is lower")
        lines.append(f"- Robot-missing variations, robot only vs cotrain: SR {a['mean']:.0f} % vs {b['mean']:.0f} % "
                     f"({verdict}).")
    for p in ("cotrain_keypoints", "cotrain_overlay", "cotrain_rgb"):
        if p in table and "cotrain" in table:
            a, b = g("cotrain", "missing", "sr"), g(p, "missing", "sr")
            lines.append(f"- {LABELS[p]}: robot-missing SR {b['mean']:.0f} % vs cotrain {a['mean']:.0f} % "
                         f"({'overlapping intervals' if _overlap(a, b) else 'intervals apart'}).")
    return lines


def section(cfg: TransferConfig, results: dict, out: Path, wall_s: float, complete: bool) -> str:
    t = results["timings_s"]
    tasks = (f"tasks {', '.join(f'`{t}`' for t in cfg.tasks)} (one multi-task model per run)" if len(cfg.tasks) > 1
             else f"task `{cfg.tasks[0]}`")
    settings = (f"{tasks}; robot demos "
                f"{cfg.robot_episodes} per task and seen variation ({', '.join(cfg.seen)}); human demos "
                f"{cfg.human_episodes} per task and variation ({', '.join(cfg.variations)}); held-out robot demos "
                f"{cfg.heldout_episodes} per task and variation (world seed {cfg.world_seed}, held-out and rollout seeds derived); "
                f"preset `{cfg.preset}`, VAE {cfg.vae_steps} steps, train {cfg.steps} steps"
                f"{'' if not cfg.action_steps else f' (+{cfg.action_steps} Action-Expert steps)'}, batch {cfg.batch_size}, "
                f"lr {cfg.lr:g}; seeds 0-{cfg.seeds - 1}; {cfg.rollouts} rollouts per task, variation, policy and seed, time "
                f"limit {cfg.time_limit:g} x the scripted demo length, {cfg.execute_s:g} s executed per sampled chunk; "
                f"{cfg.workers} parallel processes, 1 torch thread each")
    timing = ", ".join(f"{k} {v / 60:.1f} min" for k, v in t.items())
    lines = [f"## transfer benchmark (`skelpipe bench transfer`{' --smoke' if cfg.smoke else ''})", "",
             f"Measured {dt.date.today().isoformat()} on {machine()} (shared with other jobs while it ran)."
             + ("" if complete else " **Partial run: see the note below.**"), "",
             f"Settings: {settings}.", "", f"Wall time: {timing} (this script: {wall_s / 60:.1f} min).", "",
             markdown_table(cfg, results["table"]).rstrip(), "",
             "SR / PSR: % of rollouts, pooled over seeds and rollouts, 95 % two-level bootstrap interval "
             "(seeds, then rollouts). Action error: open-loop `skelpipe evaluate` end-effector position error "
             "on the held-out robot demos (mm), mean over seeds [bootstrap interval over seeds].", "",
             "![transfer benchmark](img/transfer.png)", "", "Reading (computed from the table):", ""]
    lines += reading(cfg, results["table"])
    lines += ["", f"Every rollout: `{out}/results.json`; rerun with `python benchmarks/transfer.py --from {out}`."]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("transfer_out"))
    ap.add_argument("--from", dest="existing", type=Path, help="report an existing OUT without running")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    out = args.existing or args.out
    cfg = TransferConfig.smoke_config(out) if args.smoke else TransferConfig(out=out, seeds=args.seeds)
    t0 = time.perf_counter()
    if args.existing:
        saved = json.loads((out / "results.json").read_text())
        cfg = TransferConfig.from_json(saved["config"], out)
        results = saved
    else:
        results = run(cfg)
    n_expected = (3 + len(cfg.variants)) * cfg.seeds * len(cfg.tasks) * len(cfg.variations)
    complete = len(results["rollouts"]) == n_expected
    text = section(cfg, results, out, time.perf_counter() - t0, complete)
    print(text)
    if not args.no_write:
        img = ROOT / "docs" / "img"
        img.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out / "transfer.png", img / "transfer.png")
        write_section("transfer", text)


if __name__ == "__main__":
    main()
