"""Benchmark of ``skelpipe ingest-robot`` on generated bimanual bags.

Bags: ROS 2 MCAP, 30 fps 640x480 JPEG camera, 100 Hz joint states (two topics), FR3 + XHand
stand-in (``fr3_xhand``), stored frames resized to ``--size`` (default 320x240). For each duration:

- ingest: the whole stage (probe, stream, sync, FK, projection, decode, resize, encode, pack) in a
  fresh process, one worker, 1 torch thread: frames/s, peak RSS, time shares by section;
- floor: in a fresh process, read the same JPEG messages, decode, resize, encode to mp4 with the
  same encoder settings — the unavoidable work; ratio = ingest frames/s / floor frames/s.

Usage: ``python benchmarks/ingest_robot.py [--durations 60 240] [--work DIR] [--no-docs]``.
Writes its section of ``docs/benchmarks.md`` between the ``ingest_robot`` markers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
START, END = "<!-- ingest_robot:start -->", "<!-- ingest_robot:end -->"


def _child_ingest(bag: str, out: str, width: int, height: int) -> dict:
    import torch

    torch.set_num_threads(1)
    from skelpipe.stages.ingest_robot import IngestRobotConfig, run

    t0 = time.perf_counter()
    res = run(IngestRobotConfig(bags=(Path(bag),), embodiment="fr3_xhand", out=Path(out), quiet=True, workers=1,
                                overrides=(f"camera.resize={{width: {width}, height: {height}}}",)))
    wall = time.perf_counter() - t0
    ep = res.episodes[0]
    return {"wall_s": wall, "frames": ep["frames"], "timings_s": ep["timings_s"],
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _child_floor(bag: str, out: str, width: int, height: int) -> dict:
    import cv2
    import numpy as np

    cv2.setNumThreads(1)
    from skelpipe.robot.bags import open_bag
    from skelpipe.video import VideoSettings, VideoWriter

    t0 = time.perf_counter()
    n = 0
    with open_bag(bag) as b, VideoWriter(Path(out) / "floor.mp4", width, height, 30, VideoSettings()) as vw:
        for m in b.messages(["/camera/color/image_raw/compressed"]):
            bgr = cv2.imdecode(np.frombuffer(m.msg.data, np.uint8), cv2.IMREAD_COLOR)
            rgb = cv2.cvtColor(cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
            vw.write(rgb)
            n += 1
    return {"wall_s": time.perf_counter() - t0, "frames": n,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _run_child(mode: str, bag: Path, out: Path, width: int, height: int) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, __file__, "--child", mode, str(bag), str(out), str(width), str(height)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO)
    if proc.returncode != 0:
        raise SystemExit(f"{mode} child failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def make_bag(work: Path, duration: float) -> Path:
    from skelpipe.robot.synth import SynthSpec, write_synthetic_bag

    folder = work / f"bag_{int(duration)}s"
    existing = list(folder.glob("*.mcap"))
    if existing:
        return existing[0]
    spec = SynthSpec(fmt="ros2_mcap", duration_s=duration, width=640, height=480, jpeg_quality=85,
                     drop_frames=tuple(range(97, int(duration * 30), 211)))
    return write_synthetic_bag(folder, spec).path


def table(rows: list[dict], size: tuple[int, int]) -> str:
    lines = [
        f"Generated ROS 2 MCAP bags, 30 fps 640x480 JPEG + 100 Hz joint states (2 topics, 38 joints), "
        f"`fr3_xhand`, stored at {size[0]}x{size[1]}; one worker, 1 torch thread; "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs (shared machine: +-15 %).",
        "",
        "| bag | frames | ingest frames/s | floor frames/s | ratio to floor | peak RSS ingest / floor (MB) "
        "| FK + projection share | decode / resize / write (encode+parquet) share |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ing, flo = r["ingest"], r["floor"]
        t = ing["timings_s"]
        total = ing["wall_s"]
        lines.append(
            f"| {r['duration']:.0f} s | {ing['frames']} | {ing['frames'] / ing['wall_s']:.1f} | "
            f"{flo['frames'] / flo['wall_s']:.1f} | {(ing['frames'] / ing['wall_s']) / (flo['frames'] / flo['wall_s']):.2f} | "
            f"{ing['peak_rss_mb']:.0f} / {flo['peak_rss_mb']:.0f} | {100 * t.get('fk_project', 0) / total:.1f} % | "
            f"{100 * t.get('decode', 0) / total:.0f} / {100 * t.get('resize', 0) / total:.0f} / "
            f"{100 * t.get('write', 0) / total:.0f} % |")
    lines += ["", "Floor = read the JPEG messages from the same bag + decode + resize + encode (same encoder "
                  "settings), in the same run. Ingest wall time is the whole stage: probe, hashing, streaming "
                  "sync, batched FK, projection, decode, resize, encode, parquet and pack.",
              f"Command: `python benchmarks/ingest_robot.py --durations {' '.join(str(int(r['duration'])) for r in rows)}`."]
    return "\n".join(lines)


def write_docs(section: str) -> None:
    path = REPO / "docs" / "benchmarks.md"
    text = path.read_text() if path.is_file() else "# Benchmarks\n"
    block = f"{START}\n## ingest-robot\n\n{section}\n{END}"
    if START in text and END in text:
        head, rest = text.split(START, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[60.0, 240.0], help="bag lengths, seconds")
    ap.add_argument("--size", type=int, nargs=2, default=[320, 240], help="stored frame size, pixels")
    ap.add_argument("--work", type=Path, default=None, help="folder for the bags (kept between runs)")
    ap.add_argument("--no-docs", action="store_true", help="do not update docs/benchmarks.md")
    args = ap.parse_args()
    work = args.work or Path(tempfile.gettempdir()) / "skelpipe_bench_ingest_robot"
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for d in args.durations:
        t0 = time.perf_counter()
        bag = make_bag(work, d)
        print(f"bag {d:.0f} s: {bag} ({bag.stat().st_size / 1e6:.0f} MB, {time.perf_counter() - t0:.0f} s)", flush=True)
        with tempfile.TemporaryDirectory(dir=work) as tmp:
            ingest = _run_child("ingest", bag, Path(tmp) / "ds", *args.size)
        with tempfile.TemporaryDirectory(dir=work) as tmp:
            floor = _run_child("floor", bag, Path(tmp), *args.size)
        rows.append({"duration": d, "ingest": ingest, "floor": floor})
        print(json.dumps(rows[-1]), flush=True)
    section = table(rows, tuple(args.size))
    print(section)
    if not args.no_docs:
        write_docs(section)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        mode, bag, out, w, h = sys.argv[2:7]
        fn = _child_ingest if mode == "ingest" else _child_floor
        print(json.dumps(fn(bag, out, int(w), int(h))))
    else:
        main()
