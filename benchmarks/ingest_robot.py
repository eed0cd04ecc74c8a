"""Benchmark of ``skelpipe ingest-robot`` on generated bimanual bags.

Bags: ROS 2 MCAP, 30 fps 640x480 JPEG camera, 100 Hz joint states (two topics), FR3 + XHand
stand-in (``fr3_xhand``), stored frames resized to ``--size`` (default 320x240). For each duration:

- ingest: the whole stage (probe, stream, sync, FK, projection, decode, resize, encode, pack) in a
  fresh process, one worker: frames/s, peak RSS, time shares by section;
- floor: in a fresh process, read the same JPEG messages, decode, resize, encode to mp4 with the
  same encoder settings — the unavoidable work; ratio = ingest frames/s / floor frames/s.

Then a collection: ``--collection`` copies of one ``--collection-duration`` bag, ingested by one
command with ``--workers 1`` and ``--workers 2`` against the floor over the same files (one or two
floor processes, each on its share of the files), and the per-recording fixed cost: in one warm
process, recordings of two lengths are ingested in turn and ``wall = fixed + frames x per_frame``
is solved for ``fixed`` (everything but per-frame work, including the run's commit and pack).
Start-up: ``skelpipe --help`` and the whole command on a 2 s bag, from process start.

Usage: ``python benchmarks/ingest_robot.py [--durations 60 240] [--collection 200] [--work DIR]
[--before REF] [--no-docs]``; ``--before`` also ingests the collection with an earlier commit's code
in the same run (a before / after table). Writes its section of ``docs/benchmarks.md`` between the ``ingest_robot`` markers.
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

from common import cpu_steal_s, warm_imports, write_section

REPO = Path(__file__).resolve().parents[1]


def peak_rss_mb() -> float:
    """Peak resident memory of this process image (VmHWM; unlike ru_maxrss it is not inherited
    from the parent across fork + exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024




def _resize_override(width: int, height: int) -> tuple[str, ...]:
    return (f"camera.resize={{width: {width}, height: {height}}}",)


def _child_ingest(bags: list[str], out: str, width: int, height: int, workers: int = 1) -> dict:
    import cv2

    cv2.setNumThreads(1)
    t_import = time.perf_counter()
    from skelpipe.stages.ingest_robot import IngestRobotConfig, run_ingest_robot

    warm_imports()
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_ingest_robot(IngestRobotConfig(bags=tuple(Path(b) for b in bags), embodiment="fr3_xhand", out=Path(out), quiet=True,
                                workers=workers, overrides=_resize_override(width, height)))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    cpu += sum(getattr(resource.getrusage(resource.RUSAGE_CHILDREN), f) for f in ("ru_utime", "ru_stime"))
    eps = res.episodes
    timings: dict[str, float] = {}
    for ep in eps:
        for k, v in ep["timings_s"].items():
            timings[k] = timings.get(k, 0.0) + v
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024     # the pool's workers, if any
    return {"wall_s": wall, "cpu_s": cpu, "import_s": t0 - t_import, "frames": sum(ep["frames"] for ep in eps),
            "timings_s": timings, "peak_rss_mb": max(peak_rss_mb(), children)}


def _child_floor(bags: list[str], out: str, width: int, height: int, reduced: bool = False) -> dict:
    import cv2
    import numpy as np

    cv2.setNumThreads(1)
    from skelpipe.robot.bags import open_bag
    from skelpipe.video import VideoSettings, VideoWriter

    t0, c0 = time.perf_counter(), time.process_time()
    n = 0
    Path(out).mkdir(parents=True, exist_ok=True)
    for i, bag in enumerate(bags):
        with open_bag(bag) as b, VideoWriter(Path(out) / f"floor{i}.mp4", width, height, 30, VideoSettings()) as vw:
            for m in b.messages(["/camera/color/image_raw/compressed"]):
                flag = cv2.IMREAD_REDUCED_COLOR_2 if reduced else cv2.IMREAD_COLOR
                bgr = cv2.imdecode(np.frombuffer(m.msg.data, np.uint8), flag)
                rgb = cv2.cvtColor(cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
                vw.write(rgb)
                n += 1
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "frames": n,
            "peak_rss_mb": peak_rss_mb()}


def _child_fixed(short: str, long: str, out: str, width: int, height: int, repeats: int) -> dict:
    """wall = fixed + frames x per_frame, from alternating runs on two bag lengths in one warm process."""
    import shutil

    import cv2
    import numpy as np

    cv2.setNumThreads(1)
    from skelpipe.stages.ingest_robot import IngestRobotConfig, run_ingest_robot

    warm_imports()

    def one(bag: str, k: int) -> tuple[int, float]:
        dest = Path(out) / f"d{k}"
        t0 = time.perf_counter()
        res = run_ingest_robot(IngestRobotConfig(bags=(Path(bag),), embodiment="fr3_xhand", out=dest, quiet=True, workers=1,
                                    overrides=_resize_override(width, height)))
        wall = time.perf_counter() - t0
        shutil.rmtree(dest)
        return res.episodes[0]["frames"], wall

    one(short, -1)                                                    # warm: imports, caches
    samples = [one(bag, 2 * k + j) for k in range(repeats) for j, bag in enumerate((short, long))]
    frames = np.array([f for f, _ in samples], float)
    walls = np.array([w for _, w in samples])
    per_frame, fixed = np.polyfit(frames, walls, 1)
    return {"fixed_s": float(fixed), "per_frame_ms": 1e3 * float(per_frame),
            "samples": [[int(f), float(w)] for f, w in samples]}


def _run_child(mode: str, bags: list[Path], out: Path, width: int, height: int, extra: str = "",
               code: Path | None = None) -> dict:
    """One measurement in a fresh process; ``code``: a folder holding another version's ``skelpipe``
    package, imported instead of this checkout's (``--before``)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    if code is not None:
        env["PYTHONPATH"] = str(code)
    cmd = [sys.executable, __file__, "--child", mode, ",".join(map(str, bags)), str(out), str(width), str(height),
           extra]
    steal0, t0 = cpu_steal_s(), time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO)
    if proc.returncode != 0:
        raise SystemExit(f"{mode} child failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1]) | {"steal_s": cpu_steal_s() - steal0,
                                                                "process_wall_s": time.perf_counter() - t0}


def _parallel_floor(bags: list[Path], out: Path, width: int, height: int, processes: int) -> dict:
    """The reduced-decode floor over ``bags`` in ``processes`` concurrent processes (wall = the slowest)."""
    from concurrent.futures import ThreadPoolExecutor

    shares = [bags[i::processes] for i in range(processes)]
    t0, steal0 = time.perf_counter(), cpu_steal_s()
    with ThreadPoolExecutor(processes) as pool:
        parts = list(pool.map(lambda k: _run_child("floor_reduced", shares[k], out / f"p{k}", width, height),
                              range(processes)))
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "process_wall_s": wall, "frames": sum(p["frames"] for p in parts),
            "cpu_s": sum(p["cpu_s"] for p in parts), "steal_s": cpu_steal_s() - steal0,
            "peak_rss_mb": max(p["peak_rss_mb"] for p in parts)}


def checkout(work: Path, ref: str) -> tuple[Path, str]:
    """The ``skelpipe`` package of git ``ref`` extracted under ``work`` (kept between runs), and the
    commit's short hash."""
    import tarfile
    from io import BytesIO

    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", ref], capture_output=True, text=True,
                         check=True).stdout.strip()
    dest = work / f"code_{sha}"
    if not (dest / "skelpipe").is_dir():
        archive = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", sha, "skelpipe"],
                                 capture_output=True, check=True).stdout
        with tarfile.open(fileobj=BytesIO(archive)) as tar:
            tar.extractall(dest, filter="data")
    return dest, sha


def collection_rows(work: Path, count: int, duration: float, size: tuple[int, int],
                    before: Path | None = None) -> list[dict]:
    """Ingest ``count`` copies of one ``duration`` bag with 1 and 2 workers, each against the floor
    over the same files in the same run (and, with ``before``, that version's code right after)."""
    import shutil

    src = make_bag(work, duration)
    folder = work / f"collection_{count}x{int(duration)}s"
    if len(list(folder.glob("*.mcap"))) != count:
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        for i in range(count):
            shutil.copyfile(src, folder / f"rec_{i:04d}.mcap")
    bags = sorted(folder.glob("*.mcap"))
    rows = []
    for workers in (1, 2):
        with tempfile.TemporaryDirectory(dir=work) as tmp:
            floor = _parallel_floor(bags, Path(tmp) / "floor", *size, workers)
        with tempfile.TemporaryDirectory(dir=work) as tmp:
            ingest = _run_child("ingest", bags, Path(tmp) / "out", *size, extra=str(workers))
        rows.append({"workers": workers, "count": count, "duration": duration, "ingest": ingest, "floor": floor})
        if before is not None:
            with tempfile.TemporaryDirectory(dir=work) as tmp:
                rows[-1]["before"] = _run_child("ingest", bags, Path(tmp) / "out", *size, extra=str(workers),
                                                code=before)
        print(json.dumps(rows[-1]), flush=True)
    return rows


def startup_rows(work: Path) -> dict:
    """Seconds from process start: ``skelpipe --help`` (best of 3) and a whole ingest of a 2 s bag."""
    exe = [sys.executable, "-m", "skelpipe.cli"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    helps = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run(exe + ["--help"], capture_output=True, check=True, env=env, cwd=REPO)
        helps.append(time.perf_counter() - t0)
    bag = make_bag(work, 2.0)
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        t0 = time.perf_counter()
        subprocess.run(exe + ["ingest-robot", str(bag), "-e", "fr3_xhand", "-o", str(Path(tmp) / "o"), "-q"],
                       capture_output=True, check=True, env=env, cwd=REPO)
        whole = time.perf_counter() - t0
    return {"help_s": min(helps), "ingest_2s_bag_s": whole}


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


def cpu_ms(run: dict) -> float:
    """CPU time (every thread and worker process) per frame, ms."""
    return 1e3 * run["cpu_s"] / run["frames"]


def steal_pct(run: dict) -> float:
    """CPU time the host took while the run's process lived, % of the machine's CPU time."""
    return 100 * run["steal_s"] / (run["process_wall_s"] * (os.cpu_count() or 1))


def table(rows: list[dict], size: tuple[int, int]) -> str:
    lines = [
        f"Generated ROS 2 MCAP bags, 30 fps 640x480 JPEG + 100 Hz joint states (2 topics, 38 joints), "
        f"`fr3_xhand`, stored at {size[0]}x{size[1]}; one worker (its encoder thread included); "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs shared with other jobs "
        + (f"(fastest of {rows[0]['repeats']} alternating runs each)." if rows[0].get("repeats", 1) > 1
           else "(one run each, alternating)."),
        "",
        "| bag | frames | ingest frames/s | floor frames/s (full / reduced decode) | ratio to floor (full / reduced) "
        "| CPU ms/frame ingest / reduced floor | host steal during ingest / reduced floor "
        "| peak RSS ingest / floor (MB, VmHWM) | FK + projection share | decode / resize / write (encode+parquet) share |",
        "|---|---|---|---|---|---|---|---|---|---|",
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
            f"{cpu_ms(ing):.2f} / {cpu_ms(r['floor_reduced']):.2f} | "
            f"{steal_pct(ing):.0f} / {steal_pct(r['floor_reduced']):.0f} % | "
            f"{ing['peak_rss_mb']:.0f} / {flo['peak_rss_mb']:.0f} | {100 * t.get('fk_project', 0) / total:.1f} % | "
            f"{100 * t.get('decode', 0) / total:.0f} / {100 * t.get('resize', 0) / total:.0f} / "
            f"{100 * t.get('write', 0) / total:.0f} % |")
    lines += ["", "Floor = read the JPEG messages from the same bag + decode + resize (INTER_AREA) + encode "
                  "(same encoder settings), in the same run, alternating with the ingest runs. Full: a full-size "
                  "JPEG decode, as the issue defines the floor. Reduced: libjpeg's scaled decode straight to 1/2 "
                  "size, which ingest-robot itself uses whenever the stored size allows (here 640x480 -> 320x240), "
                  "so the reduced floor is the like-for-like one. Ingest wall time is the whole stage in a fresh "
                  "process (library imports excluded for both: they are start-up costs, measured below), probe, "
                  "hashing, streaming sync, batched FK, "
                  "projection, decode, resize, encode, parquet and pack.",
              "",
              "How the time splits (thread CPU time on the 60 s bag, one worker, 2026-12-19; the reader and "
              "statistics figures 2026-12-22): the converter (the worker's main thread) reads the messages "
              "(rosbags' MCAP reader; JointState read straight from its CDR bytes by `skelpipe/robot/cdr.py`: "
              "about 15 us a message with the read, 0.1 ms per camera frame for its 6.7 messages, against "
              "43 us with rosbags' generic deserialiser), decodes the JPEG at reduced size "
              "(0.55-0.75 ms), synchronises, runs FK + projection (0.05-0.13 ms, numpy, batched over 64 "
              "frames) and takes the image statistics (0.1 ms, the strided grid read as a view; 0.28 ms when "
              "it was copied): about 1-1.5 ms in all. The writer's encoder thread "
              "only encodes (RGB -> YUV, x264, mux: 1.7-2.3 ms). The converter emits 64 synchronised frames at "
              "a time and the encoder's queue holds a whole chunk (`EpisodeWriter.expect_bursts`), so the two "
              "threads overlap. With one worker the encoder thread is the critical path: it is busy for the "
              "whole conversion, but 0.4-0.7 ms of each frame's wall time was spent waiting for the GIL, which "
              "the converter's Python code holds (a 0.5 ms switch interval now shortens those "
              "waits: `GIL_SWITCH_INTERVAL_S`). *CPU ms/frame* counts every thread (and "
              "worker process): it is what a second worker competes for, and the difference to the floor is "
              "the joint-state deserialisation, sync, FK, statistics, parquet and the threads' hand-offs, which "
              "the floor (image messages only, one thread) does not do. *Host steal*: CPU time the hypervisor "
              "took from this VM while the run's process lived (/proc/stat), % of the machine's CPU time. "
              "Frames are streamed, buffers hold a bounded time window and the integrity scan releases the "
              "pages it has read, so peak RSS does not grow with bag length.",
              f"Command: `python benchmarks/ingest_robot.py --durations {' '.join(str(int(r['duration'])) for r in rows)}"
              f" --repeats {rows[0].get('repeats', 1)}`."]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[60.0, 240.0], help="bag lengths, seconds")
    ap.add_argument("--size", type=int, nargs=2, default=[320, 240], help="stored frame size, pixels")
    ap.add_argument("--work", type=Path, default=None, help="folder for the bags (kept between runs)")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each (fastest kept)")
    ap.add_argument("--collection", type=int, default=200, help="recordings in the collection run (0: skip)")
    ap.add_argument("--collection-duration", type=float, default=10.0, help="seconds per collection recording")
    ap.add_argument("--before", default=None, help="git ref whose code the collection is also ingested with, "
                                                   "for a before / after table")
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
                    runs[mode].append(_run_child(mode, [bag], Path(tmp) / "out", *args.size, extra="1"))
        best = {m: min(r, key=lambda x: x["wall_s"]) | {"peak_rss_mb": max(x["peak_rss_mb"] for x in r)}
                for m, r in runs.items()}
        rows.append({"duration": d, "repeats": args.repeats} | best)
        print(json.dumps(rows[-1]), flush=True)
    section = table(rows, tuple(args.size))
    if args.collection:
        before, sha = checkout(work, args.before) if args.before else (None, "")
        coll = collection_rows(work, args.collection, args.collection_duration, tuple(args.size), before)
        with tempfile.TemporaryDirectory(dir=work) as tmp:
            fixed = _run_child("fixed", [make_bag(work, 2.0), make_bag(work, args.collection_duration)],
                               Path(tmp), *args.size, extra="3")
        section += "\n\n" + collection_table(coll, fixed, startup_rows(work), tuple(args.size), sha)
    print(section)
    if not args.no_docs:
        write_section("ingest_robot", "## ingest-robot\n\n" + section)


def collection_table(rows: list[dict], fixed: dict, startup: dict, size: tuple[int, int], before: str = "") -> str:
    r0 = rows[0]
    lines = [f"### A collection: {r0['count']} recordings of {r0['duration']:.0f} s", "",
             f"{r0['count']} copies of one generated {r0['duration']:.0f} s bag (as above), one `ingest-robot` command "
             f"(stored at {size[0]}x{size[1]}), against the reduced-decode floor over the same files in the same run "
             "(with 2 workers: two floor processes, each on half of the files).", "",
             "| workers | frames | ingest frames/s | floor frames/s | ratio to floor | CPU ms/frame ingest / floor "
             "| host steal during ingest / floor | peak RSS per process ingest / floor (MB) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        a, b = r["ingest"], r["floor"]
        fa, fb = a["frames"] / a["wall_s"], b["frames"] / b["wall_s"]
        lines.append(f"| {r['workers']} | {a['frames']} | {fa:.1f} | {fb:.1f} | {fa / fb:.2f} | "
                     f"{cpu_ms(a):.2f} / {cpu_ms(b):.2f} | {steal_pct(a):.0f} / {steal_pct(b):.0f} % | "
                     f"{a['peak_rss_mb']:.0f} / {b['peak_rss_mb']:.0f} |")
    if before:
        lines += ["", f"Before / after: the same collection ingested by commit `{before}`'s code right after each row "
                      "above (same files, same run, the floor of that row):", "",
                  "| workers | before frames/s | after frames/s | after / before | ratio to floor before / after | "
                  "CPU ms/frame before / after |", "|---|---|---|---|---|---|"]
        for r in rows:
            a, b, f = r["before"], r["ingest"], r["floor"]
            fa, fb, ff = (x["frames"] / x["wall_s"] for x in (a, b, f))
            lines.append(f"| {r['workers']} | {fa:.1f} | {fb:.1f} | {fb / fa:.2f} | {fa / ff:.2f} / {fb / ff:.2f} | "
                         f"{cpu_ms(a):.2f} / {cpu_ms(b):.2f} |")
    lines += ["", f"Per-recording fixed cost in a warm worker (everything but per-frame work, including the run's "
                  f"probe, hashing, commit and pack): **{fixed['fixed_s']:.3f} s**; per-frame cost "
                  f"{fixed['per_frame_ms']:.2f} ms (least-squares fit over alternating 2 s and "
                  f"{r0['duration']:.0f} s recordings: {len(fixed['samples'])} runs).", "",
              f"Start-up from process start: `skelpipe --help` {startup['help_s']:.2f} s; a whole `ingest-robot` "
              f"of a 2 s bag (60 frames, so the first frame comes sooner) {startup['ingest_2s_bag_s']:.2f} s. Peak RSS "
              "of an ingest worker no longer includes torch: the conversion path runs FK in numpy "
              "(`skelpipe/robot/fk.py`)."]
    return "\n".join(lines)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        mode, bags, out, w, h, extra = sys.argv[2:8]
        paths = bags.split(",")
        if mode == "ingest":
            print(json.dumps(_child_ingest(paths, out, int(w), int(h), workers=int(extra or 1))))
        elif mode == "fixed":
            print(json.dumps(_child_fixed(paths[0], paths[1], out, int(w), int(h), int(extra or 3))))
        else:
            print(json.dumps(_child_floor(paths, out, int(w), int(h), reduced=mode == "floor_reduced")))
    else:
        main()
