"""Peak RSS and wall time of every stage's command on the demo inputs, each in a fresh process.

The stages run as a user runs them (``python -m skelpipe.cli ...``, one worker, so the peak is a
worker's), on the demo's inputs: a generated 3 s bimanual FR3 + XHand MCAP, the bundled 202-frame
human clip; then ``render-overlay`` on both datasets, ``stats``, ``encode`` and a 20-step tiny
``train``. Each command runs under a small wrapper process whose ``RUSAGE_CHILDREN`` peak is the
command's alone. Also: which heavy libraries each stage's process imports.

    python benchmarks/stage_memory.py [--no-write]

Writes its section of docs/benchmarks.md between the ``stage_memory`` markers.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import machine, write_section

ROOT = Path(__file__).resolve().parents[1]


#: runs argv[1:] and prints its peak RSS (MiB) and wall time (s) as JSON
WRAPPER = """
import json, os, resource, subprocess, sys, tempfile, time
first = tempfile.mktemp(suffix=".first-frame")
t0, start = time.perf_counter(), time.time()
rc = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                    env=dict(os.environ, SKELPIPE_BENCH_FIRST_FRAME=first))
wall = time.perf_counter() - t0
if rc.returncode:
    sys.exit(rc.stderr[-2000:])
first_s = float(open(first).read()) - start if os.path.exists(first) else None
print(json.dumps({"peak_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, "wall_s": wall,
                  "first_frame_s": first_s}))
"""
#: runs the CLI like ``python -m skelpipe.cli``, noting the wall-clock time the first video frame
#: reaches a video encoder (every frame-writing stage encodes through ``VideoWriter.write``)
FIRST_FRAME_CLI = """
import os, sys, time
import skelpipe.video as video
write = video.VideoWriter.write
def first_write(self, rgb):
    video.VideoWriter.write = write
    with open(os.environ["SKELPIPE_BENCH_FIRST_FRAME"], "w") as f:
        f.write(repr(time.time()))
    return write(self, rgb)
video.VideoWriter.write = first_write
from skelpipe.cli import app
sys.argv[0] = "skelpipe"
app()
"""
FRAME_STAGES = {"ingest-robot", "lift-human", "render-overlay"}
#: prints which heavy libraries a stage's entry module imports
IMPORTS = """
import importlib, json, sys
importlib.import_module(sys.argv[1])
print(json.dumps(sorted(m for m in ("torch", "pytorch_kinematics", "matplotlib.pyplot", "mediapipe", "rerun")
                        if m in sys.modules)))
"""
STAGE_MODULES = {"ingest-robot": "skelpipe.stages.ingest_robot", "lift-human": "skelpipe.stages.lift_human",
                 "render-overlay": "skelpipe.stages.render_overlay", "stats": "skelpipe.stages.dataset_tools",
                 "encode": "skelpipe.stages.encode", "train": "skelpipe.stages.train"}


def measure(args: list[str]) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    cli = ["-c", FIRST_FRAME_CLI] if args[0] in FRAME_STAGES else ["-m", "skelpipe.cli"]
    proc = subprocess.run([sys.executable, "-c", WRAPPER, sys.executable, *cli, *args],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    if proc.returncode:
        raise SystemExit(f"skelpipe {args[0]} failed: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def imports(module: str) -> list[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", IMPORTS, module], capture_output=True, text=True, check=True,
                         env=env, cwd=ROOT).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    from skelpipe.stages.ingest_robot import make_demo_bag
    from skelpipe.stages.lift_human import demo_clip

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bag = make_demo_bag(tmp / "bag")
        robot, human = tmp / "robot", tmp / "human"
        steps = [
            ("ingest-robot", ["ingest-robot", str(bag), "-e", "fr3_xhand", "-o", str(robot), "-j", "1", "-q"]),
            ("lift-human", ["lift-human", str(demo_clip()), "--hand-size", "0.18", "-o", str(human), "-j", "1", "-q"]),
            ("render-overlay", ["render-overlay", str(robot), "-j", "1", "-q"]),
            ("render-overlay", ["render-overlay", str(human), "-j", "1", "-q"]),
            ("stats", ["stats", str(robot), str(human), "-o", str(tmp / "stats.json")]),
            ("encode", ["encode", str(robot), str(human), "-q"]),
            ("train", ["train", "--robot", str(robot), "--human", str(human), "--out", str(tmp / "run"),
                       "--steps", "20", "--batch-size", "2", "-q"]),
        ]
        for name, argv in steps:
            r = measure(argv)
            rows.append({"stage": name, "input": Path(argv[1]).name if name != "train" else "robot + human",
                         **r, "imports": imports(STAGE_MODULES[name])})
            print(json.dumps(rows[-1]), flush=True)
    help_s = min(measure(["--help"])["wall_s"] for _ in range(3))
    lines = ["## Peak memory and wall time per stage", "",
             f"Each command in a fresh process, one worker, on the demo's inputs (3 s bimanual MCAP, 90 frames; "
             f"the 202-frame bundled clip); peak RSS of the command's process (`RUSAGE_CHILDREN` of a wrapper). "
             f"Machine: {machine()}; {time.strftime('%Y-%m-%d')}.", "",
             "| stage | input | wall (s, from process start) | first frame (s, from process start) | peak RSS (MiB) "
             "| heavy libraries imported with the stage module |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        first = f"{r['first_frame_s']:.2f}" if r.get("first_frame_s") is not None else "-"
        lines.append(f"| `{r['stage']}` | {r['input']} | {r['wall_s']:.2f} | {first} | {r['peak_mib']:.0f} | "
                     f"{', '.join(r['imports']) or 'none'} |")
    lines += ["", "*First frame*: the moment the stage hands its first video frame to the encoder "
              "(`VideoWriter.write`, patched by the benchmark's launcher; the goal is < 2 s), measured from "
              "just before the process is started.",
              "", f"`skelpipe --help`: {help_s:.2f} s (best of 3). Run: `.venv/bin/python benchmarks/stage_memory.py`."]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_section("stage_memory", text)


if __name__ == "__main__":
    main()
