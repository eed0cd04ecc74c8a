"""Benchmark of `skelpipe lift-human`: frames/s split into decode, estimator, optimisation, writing.

Runs the real stage (MediaPipe Tasks, two hands) on the bundled clip and on the real clips in
../shared/data/human when present, plus a two-hand clip built from a real video beside its
mirror image. Prints a table and writes it into docs/benchmarks.md between the
``<!-- lift_human:start -->`` / ``<!-- lift_human:end -->`` markers. Exits 1 if the
optimisation costs more than 5 % of the estimator's time.

    python benchmarks/lift_human.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

import numpy as np  # noqa: E402

from skelpipe.stages.lift_human import HandSize, LiftHumanConfig, demo_clip, run  # noqa: E402
from skelpipe.video import VideoWriter, iter_frames, probe  # noqa: E402

from common import machine, write_section  # noqa: E402  (benchmarks/common.py)
MAX_OPTIMISATION_SHARE = 0.05


def mirrored_clip(source: Path, out: Path, frames: int) -> Path:
    """A two-hand clip: each frame (resized to 640x360) beside its horizontal mirror."""
    import cv2

    with VideoWriter(out, 1280, 360, 30) as vw:
        for frame in iter_frames(source, count=frames):
            half = cv2.resize(frame, (640, 360), interpolation=cv2.INTER_AREA)
            vw.write(np.ascontiguousarray(np.concatenate([half, half[:, ::-1]], axis=1)))
    return out


def bench_clip(name: str, clip: Path, workdir: Path) -> dict:
    info = probe(clip)
    out = workdir / f"ds-{name}"
    t0 = time.perf_counter()
    result = run(LiftHumanConfig(clips=(clip,), out=out, hand_size=HandSize(0.18, 0.18), quiet=True))
    total = time.perf_counter() - t0
    rep = result.episodes[0].report
    t = rep["timing_s"]
    frames = rep["frames"]
    return {"name": name, "size": f"{info.width}x{info.height}", "frames": frames,
            "hands": sum(rep["detected_fraction"].values()),
            "decode": t["decode_s"] + t["decode2_s"], "estimator": t["estimator_s"], "lift": t["lift_s"],
            "write": t["write_s"], "total": total}


def fps(frames: int, seconds: float) -> str:
    return f"{frames / seconds:,.0f}" if seconds > 0 else "-"


def table(rows: list[dict]) -> str:
    lines = ["| clip | size | frames | hands/frame | decode (2 passes) | estimator | optimisation | writing "
             "| whole stage | optimisation / estimator |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['size']} | {r['frames']} | {r['hands']:.2f} | {fps(r['frames'], r['decode'])} "
                     f"| {fps(r['frames'], r['estimator'])} | {fps(r['frames'], r['lift'])} "
                     f"| {fps(r['frames'], r['write'])} | {fps(r['frames'], r['total'])} "
                     f"| {100 * r['lift'] / r['estimator']:.1f} % |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the bundled clip")
    parser.add_argument("--no-doc", action="store_true", help="do not update docs/benchmarks.md")
    args = parser.parse_args()
    human = REPO.parent / "shared" / "data" / "human"
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        clips = [("bundled demo clip (1 hand)", demo_clip())]
        if not args.quick and human.is_dir():
            dex = human / "dex_retargeting" / "human_hand_video.mp4"
            clips.append(("dex-retargeting webcam (1 hand)", dex))
            clips.append(("mirrored dex-retargeting (2 hands)", mirrored_clip(dex, work / "mirror.mp4", 300)))
        rows = [bench_clip(name.split(" (")[0].replace(" ", "-"), clip, work) | {"name": name}
                for name, clip in clips]
    text = "\n".join([
        "## lift-human (MediaPipe Tasks HandLandmarker, VIDEO mode, 2 hands max)",
        "",
        "Frames per second of each part, measured by `benchmarks/lift_human.py` inside the stage "
        f"(one worker). Machine: {machine()}; {time.strftime('%Y-%m-%d')}. Decode counts both passes "
        "(detection, then writing); writing is the h264 encode + parquet.",
        "",
        table(rows),
        "",
        "The optimisation (tracking + two-stage metric fit, vectorised over all hand-frames) must cost "
        f"at most {100 * MAX_OPTIMISATION_SHARE:.0f} % of the estimator's time.",
    ])
    print(text)
    if not args.no_doc:
        write_section("lift_human", text)
    worst = max(r["lift"] / r["estimator"] for r in rows)
    if worst > MAX_OPTIMISATION_SHARE:
        print(f"FAIL: optimisation is {100 * worst:.1f} % of the estimator's time", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
