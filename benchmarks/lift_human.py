"""Benchmark of `skelpipe lift-human`: the whole stage against the estimator alone on the same clip.

Runs the real stage (MediaPipe Tasks, two hands) on the bundled clip and on the real clips in
../shared/data/human when present, plus a two-hand clip built from a real video beside its
mirror image. For each clip, in the same run: the estimator alone (decode outside the timer, one
thread: the rate the stage is measured against), then the whole stage (decoder thread, estimator,
encoder thread, fit, parquet, pack). Prints a table and writes it into docs/benchmarks.md between
the ``<!-- lift_human:start -->`` / ``<!-- lift_human:end -->`` markers. Exits 1 if the
optimisation costs more than 5 % of the estimator's time.

    python benchmarks/lift_human.py [--quick] [--memory 1,8,16,32] [--memory-only]

Unless ``--quick``, it also runs the stage on the bundled clip looped 1x / 8x / 16x / 32x (``--memory``;
forwards, backwards, ...), each in a fresh process, and reports its peak RSS (section
``lift_human_memory``).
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

import numpy as np

from common import cpu_steal_s, machine, warm_imports, write_section
from skelpipe.human.stream import FitWindow
from skelpipe.stages.lift_human import HandSize, LiftHumanConfig, demo_clip, run_lift_human
from skelpipe.video import VideoWriter, iter_frames, probe

REPO = Path(__file__).resolve().parents[1]


MAX_OPTIMISATION_SHARE = 0.05


def mirrored_clip(source: Path, out: Path, frames: int) -> Path:
    """A two-hand clip: each frame (resized to 640x360) beside its horizontal mirror."""
    import cv2

    with VideoWriter(out, 1280, 360, 30) as vw:
        for frame in iter_frames(source, count=frames):
            half = cv2.resize(frame, (640, 360), interpolation=cv2.INTER_AREA)
            vw.write(np.ascontiguousarray(np.concatenate([half, half[:, ::-1]], axis=1)))
    return out


def estimator_only(clip: Path) -> tuple[int, float]:
    """(frames, seconds in ``detect``) of MediaPipe alone over the clip's frames, one thread."""
    from skelpipe.human.estimators import EstimatorOptions, create_estimator

    est = create_estimator("mediapipe", EstimatorOptions(), clip)
    seconds, n = 0.0, 0
    try:
        for i, frame in enumerate(iter_frames(clip)):
            w, h = frame.shape[1] // 2 * 2, frame.shape[0] // 2 * 2      # the stored (even) size
            frame = np.ascontiguousarray(frame[:h, :w])
            t0 = time.perf_counter()
            est.detect(frame, i, i / 30.0)
            seconds += time.perf_counter() - t0
            n += 1
    finally:
        est.close()
    return n, seconds


def bench_clip(name: str, clip: Path, workdir: Path) -> dict:
    warm_imports()
    info = probe(clip)
    out = workdir / f"ds-{name}"
    steal0, t0 = cpu_steal_s(), time.perf_counter()
    est_frames, est_s = estimator_only(clip)
    est_steal = (cpu_steal_s() - steal0) / (time.perf_counter() - t0)
    steal0, c0, t0 = cpu_steal_s(), time.process_time(), time.perf_counter()
    result = run_lift_human(LiftHumanConfig(clips=(clip,), out=out, hand_size=HandSize(0.18, 0.18), quiet=True))
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    stage_steal = (cpu_steal_s() - steal0) / total
    rep = result.episodes[0].report
    t = rep["timing_s"]
    frames = rep["frames"]
    return {"name": name, "size": f"{info.width}x{info.height}", "frames": frames,
            "hands": sum(rep["detected_fraction"].values()),
            "decode_wait": t["decode_wait_s"], "encode_wait": t["encode_wait_s"], "estimator": t["estimator_s"],
            "lift": t["lift_s"], "write": t["write_vectors_s"], "total": total,
            "estimator_alone": est_s, "estimator_alone_frames": est_frames, "stage_cpu": cpu,
            "steal_pct": (100 * est_steal / (os.cpu_count() or 1), 100 * stage_steal / (os.cpu_count() or 1))}


PEAK_RUN = """
import json, resource, sys
from pathlib import Path
from skelpipe.stages.lift_human import HandSize, LiftHumanConfig, run_lift_human
r = run_lift_human(LiftHumanConfig(clips=(Path(sys.argv[1]),), out=Path(sys.argv[2]), hand_size=HandSize(0.18, 0.18),
                        quiet=True, workers=1))
print(json.dumps({"frames": r.episodes[0].report["frames"],
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def looped_clip(source: Path, out: Path, times: int) -> Path:
    """``source`` played forwards, backwards, forwards, ... ``times`` times (one frame in memory)."""
    info = probe(source)
    with VideoWriter(out, info.width, info.height, max(1, round(info.fps))) as vw:
        for k in range(times):
            frames = iter_frames(source) if k % 2 == 0 else reversed(list(iter_frames(source)))
            for frame in frames:
                vw.write(frame)
    return out


def memory_rows(times: list[int], workdir: Path) -> list[dict]:
    """Peak RSS of the whole stage (fresh process, one worker) per clip length."""
    rows = []
    for n in times:
        clip = looped_clip(demo_clip(), workdir / f"loop{n}.mp4", n)
        proc = subprocess.run([sys.executable, "-c", PEAK_RUN, str(clip), str(workdir / f"mem{n}")], check=True,
                              capture_output=True, text=True, env=os.environ | {"PYTHONPATH": str(REPO)})
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]) | {"times": n})
    return rows


def fps(frames: int, seconds: float) -> str:
    return f"{frames / seconds:,.0f}" if seconds > 0 else "-"


def table(rows: list[dict]) -> str:
    lines = ["| clip | size | frames | hands/frame | estimator alone (fps) | whole stage (fps) | stage / estimator "
             "| estimator in the stage (fps) | waits for decode / encode (ms/frame) | fit (ms/frame) "
             "| fit / estimator | vector rows (ms/frame) | stage CPU, all threads (ms/frame) "
             "| host steal during estimator alone / stage |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        n = r["frames"]
        alone = r["estimator_alone_frames"] / r["estimator_alone"]
        lines.append(f"| {r['name']} | {r['size']} | {n} | {r['hands']:.2f} | {alone:.1f} | {n / r['total']:.1f} "
                     f"| {n / r['total'] / alone:.2f} | {fps(n, r['estimator'])} "
                     f"| {1e3 * r['decode_wait'] / n:.2f} / {1e3 * r['encode_wait'] / n:.2f} "
                     f"| {1e3 * r['lift'] / n:.3f} | {100 * r['lift'] / r['estimator_alone']:.2f} % "
                     f"| {1e3 * r['write'] / n:.3f} | {1e3 * r['stage_cpu'] / n:.1f} "
                     f"| {r['steal_pct'][0]:.0f} / {r['steal_pct'][1]:.0f} % |")
    return "\n".join(lines)


def memory_text(rows: list[dict]) -> str:
    """The peak-RSS section: one row per clip length, the growth per frame against the row before."""
    lines = ["## lift-human peak memory", "",
             f"Peak RSS of the whole stage (MediaPipe, one worker, fresh process) on the bundled clip looped "
             f"forwards and backwards. Machine: {machine()}; {time.strftime('%Y-%m-%d')}.", "",
             "| clip | frames | peak RSS | growth per frame over the row before |", "|---|---|---|---|"]
    for prev, r in zip([None] + rows[:-1], rows):
        per = None if prev is None else (r["peak_mb"] - prev["peak_mb"]) * 1024 / max(1, r["frames"] - prev["frames"])
        lines.append(f"| {r['times']}x | {r['frames']} | {r['peak_mb']:.0f} MiB | {'-' if per is None else f'{per:.1f} kB'} |")
    lines += ["", "Frames are bounded by the queues (4 in flight per queue). Tracking and the fit hold at most "
              f"{FitWindow().frames:,} frames of detections and fit state (`skelpipe.human.stream.FitWindow`); a "
              "longer clip is fitted in overlapping windows, so the peak stops growing once a clip spans a few "
              "windows."]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the bundled clip")
    parser.add_argument("--no-doc", action="store_true", help="do not update docs/benchmarks.md")
    parser.add_argument("--memory", default="1,8,16,32",
                        help="comma-separated loop counts for the peak-RSS table ('' or --quick: none)")
    parser.add_argument("--memory-only", action="store_true", help="only the peak-RSS table")
    args = parser.parse_args()
    if args.memory and not args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            rows = memory_rows([int(x) for x in args.memory.split(",")], Path(tmp))
        text = memory_text(rows)
        print(text)
        if not args.no_doc:
            write_section("lift_human_memory", text)
        if args.memory_only:
            return 0
    human = REPO.parent / "shared" / "data" / "human"
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        clips = [("bundled demo clip (1 hand)", demo_clip())]
        if not args.quick and human.is_dir():
            dex = human / "dex_retargeting" / "human_hand_video.mp4"
            clips.append(("MediaPipe gesture clip", human / "mediapipe_samples" / "gesture_recognizer_test_video.mp4"))
            clips.append(("dex-retargeting webcam (1 hand)", dex))
            clips.append(("mirrored dex-retargeting (2 hands)", mirrored_clip(dex, work / "mirror.mp4", 300)))
        rows = [bench_clip(name.split(" (")[0].replace(" ", "-"), clip, work) | {"name": name}
                for name, clip in clips]
    text = "\n".join([
        "## lift-human (MediaPipe Tasks HandLandmarker, VIDEO mode, 2 hands max)",
        "",
        "Measured by `benchmarks/lift_human.py` (one worker). Machine: "
        f"{machine()}; {time.strftime('%Y-%m-%d')}. *Estimator alone*: MediaPipe's `detect` over the "
        "clip's frames in the same run, decoding outside the timer, one thread. *Whole stage*: the "
        "command's work from start to the packed dataset (decoder thread, estimator, the writer's H.264 "
        "encoder thread, tracking + fit, parquet rows, pack), one decode. The waits are the time the "
        "estimator thread spent waiting for a decoded frame or for room in the encoder's queue; "
        "*estimator in the stage* is its rate while the other threads share the two cores. *Stage CPU*: "
        "every thread's CPU time per frame. *Host steal*: CPU time the hypervisor took from this VM while "
        "the run lasted (/proc/stat), % of the machine's CPU time: the estimator alone keeps one vCPU busy, "
        "the stage both, and this host takes more when both are busy.",
        "",
        table(rows),
        "",
        "The optimisation (tracking + two-stage metric fit, vectorised over all hand-frames) must cost "
        f"at most {100 * MAX_OPTIMISATION_SHARE:.0f} % of the estimator's time.",
    ])
    print(text)
    if not args.no_doc:
        write_section("lift_human", text)
    worst = max(r["lift"] / r["estimator_alone"] for r in rows)
    if worst > MAX_OPTIMISATION_SHARE:
        print(f"FAIL: optimisation is {100 * worst:.1f} % of the estimator's time", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
