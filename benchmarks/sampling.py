"""The sampler's Euler steps and the keypoint/action loss weighting, measured on the transfer world.

From a finished (or partly finished) ``skelpipe bench transfer`` folder: every robot-only run
(``runs/joint-s*``, trained with the preset's weighting) and, with ``--uniform``, one more joint run
per seed trained the same way but with uniform keypoint and action loss weights (``skelpipe train
--flow-weighting uniform``, into ``OUT/runs_uniform``) are evaluated open loop on the held-out
robot demos of the seen variations at several (V, K, A) Euler step counts. Each cell gives the
acting hand's keypoint error (u / v px) and the acting arm's action error (mm), mean over seeds,
beside the copy-forward baseline; it replaces the ``flow_sampling`` section of docs/benchmarks.md.

Usage: ``python benchmarks/sampling.py --from OUT [--uniform] [--no-write]``
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from common import machine, table, write_section
from skelpipe.bench.open_loop import run_open_loop
from skelpipe.bench.protocol import TransferConfig, world_objects, world_settings

ROOT = Path(__file__).resolve().parents[1]


STEPS = ((2, 2, 2), (5, 5, 5), (10, 10, 10), (2, 2, 10))


def train_uniform(cfg: TransferConfig, seed: int) -> Path:
    """A joint run like ``runs/joint-s<seed>`` but with uniform keypoint and action weights."""
    out = Path(cfg.out)
    run = out / "runs_uniform" / f"joint-s{seed}"
    if not (run / "model.safetensors").is_file():
        cmd = [sys.executable, "-m", "skelpipe.cli", "train", "--robot", str(out / "world" / "datasets" / "robot"),
               "--out", str(run), "--preset", cfg.preset, "--mode", "joint", "--steps", str(cfg.steps),
               "--batch-size", str(cfg.batch_size), "--lr", str(cfg.lr), "--seed", str(seed),
               "--stats", str(out / "stats.json"), "--vae", str(out / "vae"), "--threads", "1",
               "--flow-weighting", "uniform", "-q"] + (["--resume"] if (run / "run.json").is_file() else [])
        subprocess.run(cmd, check=True)
    return run


def measure(cfg: TransferConfig, run: Path, steps: tuple[int, int, int]) -> dict:
    """{metric: {predictor: value}} on the seen variations' held-out demos (mean over them)."""
    robot, rig, _ = world_objects(cfg, world_settings(cfg)[0])
    out = Path(cfg.out) / "flow_sampling" / run.parent.name / run.name / "-".join(map(str, steps))
    path = out / "open_loop.json"
    if not path.is_file():
        run_open_loop(run, Path(cfg.out) / "heldout", Path(cfg.out) / "world" / "datasets" / "robot", rig,
                      robot.acting, 0, path, steps=steps)
    res = json.loads(path.read_text())["variations"]
    seen = [res[v] for v in cfg.seen if v in res]
    return {m: {p: float(np.mean([s[m][p] for s in seen])) for p in seen[0][m]} for m in seen[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="existing", type=Path, required=True)
    ap.add_argument("--uniform", action="store_true", help="also train and measure uniform-weighted runs")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    out = args.existing
    cfg = TransferConfig.from_json(json.loads((out / "results.json").read_text())["config"], out)
    t0 = time.perf_counter()
    runs = {"bump": sorted((out / "runs").glob("joint-s*"))}
    if args.uniform:
        runs["uniform"] = [train_uniform(cfg, int(r.name.split("-s")[1])) for r in runs["bump"]]
    rows, baselines = [], {}
    for weighting, paths in runs.items():
        for steps in STEPS:
            cells = [measure(cfg, r, steps) for r in paths]

            def mean(metric: str, predictor: str, cells=cells) -> float:
                return float(np.mean([c[metric][predictor] for c in cells]))
            if not baselines:          # the baselines do not depend on the run or the sampler
                baselines = {name: {m: mean(m, name) for m in ("keypoint.u", "keypoint.v", "action.ee_position")}
                             for name in ("copy", "mean_demo")}
            rows.append([weighting, "/".join(map(str, steps)), len(paths), f"{mean('keypoint.u', 'model'):.1f}",
                         f"{mean('keypoint.v', 'model'):.1f}", f"{mean('action.ee_position', 'model'):.1f}",
                         f"{mean('action.ee_position', 'model_on_recorded_keypoints'):.1f}"])
    for name, title in (("copy", "copy forward (baseline)"), ("mean_demo", "mean robot demo (baseline)")):
        b = baselines[name]
        rows.append([title, "—", "—", f"{b['keypoint.u']:.1f}", f"{b['keypoint.v']:.1f}",
                     f"{b['action.ee_position']:.1f}", "—"])
    headers = ["keypoint / action loss weighting", "Euler steps V/K/A", "runs (seeds)", "acting hand u (px)",
               "v (px)", "action (mm)", "action on recorded keypoints (mm)"]
    text = "\n".join([
        "## Sampler steps and loss weighting (`benchmarks/sampling.py`; "
        "not in `make bench`: it reads a transfer run)", "",
        f"Measured {dt.date.today().isoformat()} on {machine()}: the robot-only runs of the transfer benchmark "
        f"(preset `{cfg.preset}`, {cfg.steps} steps) open loop on the held-out demos of {', '.join(cfg.seen)}; "
        f"{time.perf_counter() - t0:.0f} s (open-loop results already in OUT are reused).", "",
        table(headers, rows), ""])
    print(text)
    if not args.no_write:
        write_section("flow_sampling", text)


if __name__ == "__main__":
    main()
