"""The execution horizon (seconds executed per sampled chunk), chosen on robot only and validation states.

From a ``skelpipe bench transfer`` folder (finished or still training): every finished robot-only
run (``runs/joint-s*``) rolls out on the *validation* initial states of the seen variations (a seed
of their own, never the benchmark's rollout states) at several horizons. The rule, fixed before
measuring: the horizon with the highest pooled success rate; on a tie the shorter one (more
feedback). Cotrained runs and the robot-missing variations play no part in the choice. Rollouts
go to ``OUT/horizon/<h>s-n<rollouts>/rollouts``; the ``execution_horizon`` section of docs/benchmarks.md is
replaced.

Usage: ``python benchmarks/horizon.py --from OUT [--quick] [--rollouts N] [--no-write]``
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from common import machine, table, write_section
from skelpipe.bench.protocol import RolloutJob, TransferConfig, run_rollout_job
from skelpipe.bench.report import summarise

ROOT = Path(__file__).resolve().parents[1]


HORIZONS_S = (0.4, 0.8, 1.2, 2.0)


def config(out: Path, quick: bool) -> TransferConfig:
    """The folder's protocol: from its results.json, else the default (or --quick) settings."""
    saved = out / "results.json"
    if saved.is_file():
        return TransferConfig.from_json(json.loads(saved.read_text())["config"], out)
    return TransferConfig.quick_config(out) if quick else TransferConfig(out=out)


def job(cfg: TransferConfig, horizon: float, seed: int, variation: str) -> dict:
    """One robot-only run's validation rollouts at one horizon (reused when already written)."""
    j = RolloutJob("joint", seed, cfg.tasks[0], variation, Path(cfg.out) / "horizon" / f"{horizon:g}s-n{cfg.rollouts}")
    if j.path.is_file():
        return json.loads(j.path.read_text())
    return run_rollout_job(cfg.replace(execute_s=horizon), j, validation=True)


def choose(rows: dict[float, dict]) -> float:
    """The highest pooled SR; ties go to the shorter horizon."""
    return min(rows, key=lambda h: (-rows[h]["sr"]["mean"], h))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="existing", type=Path, required=True)
    ap.add_argument("--quick", action="store_true", help="a --quick folder without results.json yet")
    ap.add_argument("--rollouts", type=int, default=16, help="validation rollouts per seed, variation, horizon")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    cfg = config(args.existing, args.quick).replace(rollouts=args.rollouts)
    seeds = sorted(int(p.name.split("-s")[1]) for p in (args.existing / "runs").glob("joint-s*")
                   if (p / "model.safetensors").is_file())
    if not seeds:
        sys.exit(f"{args.existing}: no finished robot-only run (runs/joint-s*/model.safetensors)")
    t0 = time.perf_counter()
    todo = [(h, s, v) for h in HORIZONS_S for s in seeds for v in cfg.seen]
    with ProcessPoolExecutor(args.workers) as pool:
        records = list(pool.map(job, *zip(*[(cfg, h, s, v) for h, s, v in todo])))
    rows = {}
    for h in HORIZONS_S:
        mine = [r for (hh, _, _), r in zip(todo, records) if hh == h]
        rows[h] = {m: summarise([np.array([o[k] for o in r["rollouts"]], float) for r in mine])
                   for m, k in (("sr", "success"), ("psr", "psr"))}
        rows[h]["per_seed"] = [sum(o["success"] for o in r["rollouts"]) for r in mine]
    best = choose(rows)

    def ci(s: dict) -> str:
        return f"{s['mean']:.0f} [{s['ci95'][0]:.0f}, {s['ci95'][1]:.0f}]"
    body = [[f"{h:g}" + (" (chosen)" if h == best else ""), ci(r["sr"]), ci(r["psr"]),
             " / ".join(str(n) for n in r["per_seed"])] for h, r in rows.items()]
    headers = ["executed per call (s)", "SR %", "PSR %", f"successes per seed (of {args.rollouts})"]
    text = "\n".join([
        "## Execution horizon (`benchmarks/horizon.py`; not in `make bench`: it reads a transfer run)", "",
        f"Measured {dt.date.today().isoformat()} on {machine()}: the robot-only runs (seeds "
        f"{', '.join(map(str, seeds))}, preset `{cfg.preset}`, {cfg.steps} steps) of `{args.existing.name}`, "
        f"{args.rollouts} rollouts per seed on the validation initial states of {', '.join(cfg.seen)} (their own "
        f"seed: never the benchmark's rollout states); {time.perf_counter() - t0:.0f} s (rollouts already in OUT "
        "are reused). Rule fixed before "
        "measuring: highest pooled SR, ties to the shorter horizon; cotrain and the robot-missing variations "
        "take no part. SR / PSR: 95 % two-level bootstrap interval (seeds, then rollouts).", "",
        table(headers, body), "",
        f"Chosen: {best:g} s (the protocol's `execute_s` is {cfg.execute_s:g} s in the settings it read).", ""])
    print(text)
    if not args.no_write:
        write_section("execution_horizon", text)


if __name__ == "__main__":
    main()
