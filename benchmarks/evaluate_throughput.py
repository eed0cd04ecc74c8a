"""Benchmark of ``skelpipe evaluate``: anchors per second at several batch sizes.

- Data: a robot dataset of three 2 s synthetic FR3 + XHand ROS 2 MCAPs (seeds 1-3) -> ingest-robot
  -> render-overlay (128 px), made by the stages in a temporary folder, or ``--dataset D``.
- Runs: ``tiny`` and ``small`` joint runs of a few steps (throughput does not depend on training).
- Measured: the whole evaluation after its latent cache is filled (loading clips, sampling
  V -> K -> A with the preset's Euler steps, metrics, eval.json / .md / .png), and the sampling
  alone, in anchors/s, with one torch thread by default (the CLI default).

Prints a table and replaces the ``evaluate`` section of docs/benchmarks.md.
Usage: ``python benchmarks/evaluate_throughput.py [--threads 1] [--batches 1 8 32] [--dataset D] [--no-write]``
"""

from __future__ import annotations

import argparse
import datetime as dt
import tempfile
import time
from pathlib import Path

import torch

from common import table, write_section
from skelwam_model.inference.evaluate import EvaluateConfig, evaluate
from skelwam_model.training.train import TrainConfig, train

ROOT = Path(__file__).resolve().parents[1]


def make_dataset(root: Path) -> Path:
    from skelpipe.robot.synth import SynthSpec, write_synthetic_bag
    from skelpipe.stages.ingest_robot import IngestRobotConfig
    from skelpipe.stages.ingest_robot import run_ingest_robot as ingest
    from skelpipe.stages.render_overlay import RenderOverlayConfig
    from skelpipe.stages.render_overlay import run_render_overlay as render

    bags = [write_synthetic_bag(root / f"bag{s}", SynthSpec(embodiment="fr3_xhand", fmt="ros2_mcap", duration_s=2.0,
                                                            width=480, height=360, seed=s)).path for s in (1, 2, 3)]
    ingest(IngestRobotConfig(bags=tuple(bags), embodiment="fr3_xhand", out=root / "robot", task="stack cups",
                             quiet=True, workers=1))
    render(RenderOverlayConfig(root / "robot", width=128, height=128, quiet=True, workers=1))
    return root / "robot"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32])
    ap.add_argument("--dataset", type=Path)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        dataset = args.dataset or make_dataset(tmp)
        for preset in ("tiny", "small"):
            run = tmp / f"run_{preset}"
            train(TrainConfig(robot=(dataset,), out=run, preset=preset, steps=2, batch_size=2, checkpoint_every=2,
                              cache_dir=tmp / "cache", threads=args.threads, quiet=True))
            cfg = dict(run=run, datasets=(dataset,), anchor_stride=1, cache_dir=tmp / "cache",
                       threads=args.threads, quiet=True)
            evaluate(EvaluateConfig(**cfg, batch_size=8, out=tmp / "warm"))       # fills the latent cache
            for batch in args.batches:
                start = time.perf_counter()
                result = evaluate(EvaluateConfig(**cfg, batch_size=batch, out=tmp / f"ev_{preset}_{batch}"))
                wall = time.perf_counter() - start
                rows.append((preset, batch, result.anchors, result.anchors / wall, result.anchors_per_s))
    md = "\n".join([
        "### Evaluation (`benchmarks/evaluate_throughput.py`)", "",
        f"Run {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC; torch {torch.__version__}; "
        f"{torch.get_num_threads()} torch threads (shared machine: CPU numbers are indicative).", "",
        "`skelpipe evaluate` on three 2 s robot episodes at every control step (anchor stride 1), preset sampler "
        "steps (2/2/2 for tiny and small), latent cache already filled. *whole* = clips, sampling, metrics and "
        "the three output files; *sampling* = V -> K -> A alone.", "",
        table(["preset", "batch", "anchors", "whole, anchors/s", "sampling, anchors/s"], rows), "",
        "The numbers do not depend on the batch size (per-anchor noise; tests/training/test_evaluate.py), so "
        "the batch only trades memory for speed. GPU: not measured (evaluate runs on CPU)."])
    print(md)
    if not args.no_write:
        write_section("evaluate", md)


if __name__ == "__main__":
    main()
