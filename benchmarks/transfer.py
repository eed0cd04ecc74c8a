"""The human-to-robot transfer benchmark (``skelpipe bench transfer``), timed, into docs/benchmarks.md.

Runs the protocol (or, with ``--from OUT``, reads a finished ``OUT``), then replaces the
``transfer`` section of docs/benchmarks.md (``transfer_quick`` with ``--quick``) with the machine,
the settings, the wall time per step, the tables of ``table.md`` (preconditions, the claim table,
paired differences, open-loop rows beside their baselines, goal errors, the block probe), the
plot (copied to docs/img/) and a reading computed from the numbers.

Usage: ``python benchmarks/transfer.py [--out DIR] [--quick | --smoke] [--from OUT] [--no-write]`` (give
``--quick`` with ``--from`` for a quick folder)
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import shutil
import time
from pathlib import Path

from common import machine, write_section
from skelpipe.bench.protocol import TransferConfig, run_transfer
from skelpipe.bench.report import groups, label, markdown_table
from skelpipe.bench.rows import NO_HUMAN

ROOT = Path(__file__).resolve().parents[1]


def _ci(cell: dict) -> str:
    return f"{cell['mean']:.0f} % [{cell['ci95'][0]:.0f}, {cell['ci95'][1]:.0f}]"


def reading(cfg: TransferConfig, results: dict) -> list[str]:
    """Plain statements derived from the results (no interpretation beyond the intervals)."""
    table, diffs, ol = results["table"], results["differences"], results["open_loop_table"]
    failed = [p["check"] for p in results["preconditions"] if not p["ok"]]
    lines = [f"- Preconditions: {len(results['preconditions']) - len(failed)} of {len(results['preconditions'])} "
             "hold" + (f"; **failing: {'; '.join(failed)}**." if failed else ".")]
    missing = groups(cfg)["missing"]
    for var in missing:
        parts = []
        for p in ("joint", "cotrain"):
            if p in table and var in table[p]:
                parts.append(f"{label(p)} {_ci(table[p][var]['sr'])}")
        d = diffs.get("cotrain", {}).get(var)
        if d and d["mean"] is not None:
            lo, hi = d["ci95"]
            verdict = ("no difference shown (the interval contains 0)" if lo <= 0 <= hi else
                       "cotraining is higher" if lo > 0 else "cotraining is lower")
            parts.append(f"difference {d['mean']:+.0f} points [{lo:+.0f}, {hi:+.0f}]: {verdict}")
        okp = [f"{label(p + '_oracle_kp')} {_ci(table[p + '_oracle_kp'][var]['sr'])}"
               for p in ("joint", "cotrain") if p + "_oracle_kp" in table]
        lines.append(f"- `{var}`: " + "; ".join(parts + okp) + ".")
        for event in ("grasp", "place"):
            key = f"goal.{event}"
            rows = {p: ol.get(p, {}).get(var, {}) for p in ("joint", "cotrain")}
            if all(f"{key}.true" in r for r in rows.values()):
                t = {p: 100 * r[f"{key}.true"]["mean"] for p, r in rows.items()}
                d_ = {p: 100 * r[f"{key}.demo"]["mean"] for p, r in rows.items()}
                if abs(ol["truth"][var][f"{key}.demo"]["mean"] - ol["truth"][var][f"{key}.true"]["mean"]) > 0.05:
                    lines.append(f"  - predicted {event} point: robot only {t['joint']:.1f} cm from the true goal / "
                                 f"{d_['joint']:.1f} cm from the robot demos' goal; cotrain {t['cotrain']:.1f} / "
                                 f"{d_['cotrain']:.1f} cm.")
    for var in groups(cfg)["extrapolation"]:
        cells = [f"{label(p)} {_ci(table[p][var]['sr'])}" for p in ("joint", "cotrain", "joint_oracle_kp")
                 if p in table and var in table[p]]
        lines.append(f"- `{var}` (extrapolation): " + "; ".join(cells) + ".")
    human = results.get("differences_to_no_human") or {}
    if "cotrain" in human:
        for var in (*cfg.seen, *missing):
            schedule, clips = diffs.get(NO_HUMAN, {}).get(var), human["cotrain"].get(var)
            if schedule and clips:
                lines.append(f"- `{var}`, cotrain's two changes apart: the schedule alone ({label(NO_HUMAN)} - robot "
                             f"only) {_diff(schedule)}; the human clips alone (cotrain - {label(NO_HUMAN)}) "
                             f"{_diff(clips)}.")
    return lines


def _diff(cell: dict) -> str:
    lo, hi = cell["ci95"]
    return f"{cell['mean']:+.0f} points [{lo:+.0f}, {hi:+.0f}]" + (" (the interval contains 0)" if lo <= 0 <= hi else "")


def section(cfg: TransferConfig, results: dict, out: Path, wall_s: float, name: str) -> str:
    t = results["timings_s"]
    settings = (f"task {', '.join(f'`{x}`' for x in cfg.tasks)}; embodiment `{cfg.embodiment}`; robot demos "
                f"{cfg.robot_episodes} per seen variation ({', '.join(cfg.seen)}); human demos {cfg.human_episodes} "
                f"per variation ({', '.join(cfg.variations)}); held-out robot demos {cfg.heldout_episodes} per "
                f"variation (world seed {cfg.world_seed}, held-out and rollout seeds derived); preset `{cfg.preset}`, "
                f"VAE {cfg.vae_steps} steps, train {cfg.steps} steps (cotrain: {cfg.steps} MoT + "
                f"{cfg.action_steps or cfg.steps} Action-Expert steps), batch {cfg.batch_size}, lr {cfg.lr:g}; seeds "
                f"0-{cfg.seeds - 1}; {cfg.rollouts} rollouts per variation, policy and seed, time limit "
                f"{cfg.time_limit:g} x the scripted plan's length, {cfg.execute_s:g} s executed per sampled chunk; "
                f"{cfg.workers} parallel processes, 1 torch thread each; variants {', '.join(f'`{v}`' for v in cfg.variants)}")
    timing = ", ".join(f"{k} {v / 60:.1f} min" for k, v in t.items())
    if results.get("invocations", 1) > 1:
        timing += f", summed over {results['invocations']} invocations (interrupted and resumed)"
    flag = " --quick" if name.endswith("quick") else " --smoke" if cfg.smoke else ""
    lines = [f"## transfer benchmark (`skelpipe bench transfer{flag}`)", "",
             f"Measured {dt.date.today().isoformat()} on {machine()}.", "",
             f"Settings: {settings}.", "", f"Wall time: {timing}" + (f" (this script: {wall_s / 60:.1f} min)." if wall_s
                                                                    else " (reported from the finished folder)."), "",
             markdown_table(cfg, results).rstrip(), "",
             "SR / PSR: % of rollouts, pooled over seeds and rollouts, 95 % two-level bootstrap interval "
             "(seeds, then rollouts); differences are paired (same seeds and initial states). Open-loop rows: "
             "held-out robot demos, mean over episodes and seeds; the baselines are computed at the same cells.", "",
             f"![transfer benchmark](img/{name}.png)", "", "Reading (computed from the numbers):", ""]
    lines += reading(cfg, results)
    flag_from = " --quick" if name.endswith("quick") else ""
    lines += ["", f"Every rollout and open-loop cell: [`docs/data/{name}_results.json`](data/{name}_results.json) (a copy "
              f"of `results.json`); rewrite this section with `python benchmarks/transfer.py --from DIR{flag_from}`."]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("transfer_out"))
    ap.add_argument("--from", dest="existing", type=Path, help="report an existing OUT without running")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true")
    mode.add_argument("--smoke", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    out = args.existing or args.out
    make = TransferConfig.smoke_config if args.smoke else TransferConfig.quick_config if args.quick else TransferConfig
    t0 = time.perf_counter()
    if args.existing:
        saved = json.loads((out / "results.json").read_text())
        cfg, results = TransferConfig.from_json(saved["config"], out), saved
    else:
        cfg = make(out=out)
        results = run_transfer(cfg)
    name = "transfer_quick" if args.quick else "transfer"
    text = section(cfg, results, out, 0.0 if args.existing else time.perf_counter() - t0, name)
    print(text)
    if not args.no_write:
        img = ROOT / "docs" / "img"
        img.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out / "transfer.png", img / f"{name}.png")
        data = ROOT / "docs" / "data"
        data.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out / "results.json", data / f"{name}_results.json")
        write_section(name, text)


if __name__ == "__main__":
    main()
