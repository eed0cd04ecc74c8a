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

from common import write_section  # noqa: E402  (benchmarks/common.py)

REPO = Path(__file__).resolve().parents[1]


def peak_rss_mb() -> float:
    """Peak resident memory of this process image (VmHWM; unlike ru_maxrss it is not inherited
    from the parent across fork + exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024




def _child_ingest(bag: str, out: str, width: int, height: int) -> dict:
    import torch

    torch.set_num_threads(1)
    import cv2

    cv2.setNumThreads(1)
    import pytorch_kinematics  # noqa: F401 - library import time is not throughput (the floor's are outside too)

    from skelpipe.stages.ingest_robot import IngestRobotConfig, run

    t0 = time.perf_counter()
    res = run(IngestRobotConfig(bags=(Path(bag),), embodiment="fr3_xhand", out=Path(out), quiet=True, workers=1,
                                overrides=(f"camera.resize={{width: {width}, height: {height}}}",)))
    wall = time.perf_counter() - t0
    ep = res.episodes[0]
    return {"wall_s": wall, "frames": ep["frames"], "timings_s": ep["timings_s"],
            "peak_rss_mb": peak_rss_mb()}


def _child_floor(bag: str, out: str, width: int, height: int, reduced: bool = False) -> dict:
    import cv2
    import numpy as np

    cv2.setNumThreads(1)
    from skelpipe.robot.bags import open_bag
    from skelpipe.video import VideoSettings, VideoWriter

    t0 = time.perf_counter()
    n = 0
    Path(out).mkdir(parents=True, exist_ok=True)
    with open_bag(bag) as b, VideoWriter(Path(out) / "floor.mp4", width, height, 30, VideoSettings()) as vw:
        for m in b.messages(["/camera/color/image_raw/compressed"]):
            flag = cv2.IMREAD_REDUCED_COLOR_2 if reduced else cv2.IMREAD_COLOR
            bgr = cv2.imdecode(np.frombuffer(m.msg.data, np.uint8), flag)
            rgb = cv2.cvtColor(cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
            vw.write(rgb)
            n += 1
    return {"wall_s": time.perf_counter() - t0, "frames": n,
            "peak_rss_mb": peak_rss_mb()}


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
    tmp = work / f"partial_bag_{int(duration)}s"
    if tmp.exists():
        import shutil

        shutil.rmtree(tmp)
    write_synthetic_bag(tmp, spec)
    tmp.rename(folder)  # complete bags only: an interrupted run leaves no half-written bag behind
    return next(folder.glob("*.mcap"))


def table(rows: list[dict], size: tuple[int, int]) -> str:
    lines = [
        f"Generated ROS 2 MCAP bags, 30 fps 640x480 JPEG + 100 Hz joint states (2 topics, 38 joints), "
        f"`fr3_xhand`, stored at {size[0]}x{size[1]}; one worker, 1 torch thread; "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs shared with other jobs "
        f"(fastest of {rows[0].get('repeats', 1)} alternating runs each).",
        "",
        "| bag | frames | ingest frames/s | floor frames/s (full / reduced decode) | ratio to floor (full / reduced) "
        "| peak RSS ingest / floor (MB, VmHWM) | FK + projection share | decode / resize / write (encode+parquet) share |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ing, flo = r["ingest"], r["floor"]
        t = ing["timings_s"]
        total = ing["wall_s"]
        fps = {k: r[k]["frames"] / r[k]["wall_s"] for k in ("ingest", "floor", "floor_reduced")}
        lines.append(
            f"| {r['duration']:.0f} s | {ing['frames']} | {fps['ingest']:.1f} | "
            f"{fps['floor']:.1f} / {fps['floor_reduced']:.1f} | "
            f"{fps['ingest'] / fps['floor']:.2f} / {fps['ingest'] / fps['floor_reduced']:.2f} | "
            f"{ing['peak_rss_mb']:.0f} / {flo['peak_rss_mb']:.0f} | {100 * t.get('fk_project', 0) / total:.1f} % | "
            f"{100 * t.get('decode', 0) / total:.0f} / {100 * t.get('resize', 0) / total:.0f} / "
            f"{100 * t.get('write', 0) / total:.0f} % |")
    lines += ["", "Floor = read the JPEG messages from the same bag + decode + resize (INTER_AREA) + encode "
                  "(same encoder settings), in the same run, alternating with the ingest runs. Full: a full-size "
                  "JPEG decode, as the issue defines the floor. Reduced: libjpeg's scaled decode straight to 1/2 "
                  "size, which ingest-robot itself uses whenever the stored size allows (here 640x480 -> 320x240), "
                  "so the reduced floor is the like-for-like one. Ingest wall time is the whole stage in a fresh "
                  "process (library imports excluded for both, as they are start-up costs: pytorch-kinematics takes "
                  "~1.3 s to import), probe, hashing, streaming sync, batched FK, "
                  "projection, decode, resize, encode, parquet and pack.",
              "",
              "Where ingest spends time beyond the floor (per frame, measured with the section timers and "
              "cProfile): the dataset writer's per-frame statistics + parquet (~0.3-0.4 ms), deserialising "
              "2 x 100 Hz JointState messages with rosbags (~0.25 ms), synchronisation bookkeeping (~0.2 ms), "
              "FK + projection (~0.1 ms, batched over 64 frames), plus ~0.7 s per run for probe, hashing, "
              "commit and pack. Peak RSS is the torch + pytorch-kinematics baseline (~500 MB of the total) and "
              "does not grow with bag length: buffers hold a bounded time window and frames are streamed.",
              f"Command: `python benchmarks/ingest_robot.py --durations {' '.join(str(int(r['duration'])) for r in rows)}"
              f" --repeats {rows[0].get('repeats', 1)}`."]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[60.0, 240.0], help="bag lengths, seconds")
    ap.add_argument("--size", type=int, nargs=2, default=[320, 240], help="stored frame size, pixels")
    ap.add_argument("--work", type=Path, default=None, help="folder for the bags (kept between runs)")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each (fastest kept)")
    ap.add_argument("--no-docs", action="store_true", help="do not update docs/benchmarks.md")
    args = ap.parse_args()
    work = args.work or Path(tempfile.gettempdir()) / "skelpipe_bench_ingest_robot"
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for d in args.durations:
        t0 = time.perf_counter()
        bag = make_bag(work, d)
        print(f"bag {d:.0f} s: {bag} ({bag.stat().st_size / 1e6:.0f} MB, {time.perf_counter() - t0:.0f} s)", flush=True)
        runs: dict[str, list[dict]] = {"ingest": [], "floor": [], "floor_reduced": []}
        for _ in range(args.repeats):  # alternate, keep the fastest of each (the machine is shared)
            for mode in ("floor", "ingest", "floor_reduced"):
                with tempfile.TemporaryDirectory(dir=work) as tmp:
                    runs[mode].append(_run_child(mode, bag, Path(tmp) / "out", *args.size))
        best = {m: min(r, key=lambda x: x["wall_s"]) | {"peak_rss_mb": max(x["peak_rss_mb"] for x in r)}
                for m, r in runs.items()}
        rows.append({"duration": d, "repeats": args.repeats} | best)
        print(json.dumps(rows[-1]), flush=True)
    section = table(rows, tuple(args.size))
    print(section)
    if not args.no_docs:
        write_section("ingest_robot", "## ingest-robot\n\n" + section)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        mode, bag, out, w, h = sys.argv[2:7]
        if mode == "ingest":
            print(json.dumps(_child_ingest(bag, out, int(w), int(h))))
        else:
            print(json.dumps(_child_floor(bag, out, int(w), int(h), reduced=mode == "floor_reduced")))
    else:
        main()
