"""Benchmark: overlay render + encode at 384x384 against the floor (decode + resize + encode).

Both pipelines decode the same real video (../shared/data, or a generated one if that is
absent), map every frame through the same frame transform and encode 384x384 H.264 with the
dataset's default settings; the overlay pipeline also draws two synthetic hands with
``draw_overlay``. Reported: frames/s of each (best of ``--repeats`` alternating runs), the ratio
(target >= 0.85), and draw_overlay alone in ms/frame. Writes its section into docs/benchmarks.md.

    .venv/bin/python benchmarks/render_overlay.py [--frames 300] [--repeats 3] [--no-write]
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from itertools import islice
from pathlib import Path

import cv2
import numpy as np

from common import write_section
from skelpipe.camera import Intrinsics
from skelpipe.keypoints import from_uvd
from skelpipe.overlay import FrameTransform, OverlayStyle, draw_overlay
from skelpipe.video import VideoSettings, VideoWriter, iter_frames, probe

ROOT = Path(__file__).resolve().parents[1]


VIDEO = ROOT / ".." / "shared" / "data" / "human" / "dex_retargeting" / "human_hand_video.mp4"

SIZE = 384


def hand_points(t: int, side: float) -> np.ndarray:
    """(21, 3) camera-frame metres of a hand whose fingers open and close over time t (frames)."""
    wrist = np.array([0.09 * side + 0.02 * np.sin(t / 15), 0.08, 0.55 + 0.1 * np.sin(t / 40)])
    points = [wrist]
    for f, angle in enumerate((-1.1, -0.45, -0.12, 0.2, 0.5)):
        direction = np.array([side * np.sin(angle), -np.cos(angle), 0.02 * np.sin(t / 10 + f)])
        position = wrist.copy()
        for length in ((0.04, 0.035, 0.03, 0.025) if f == 0 else (0.095, 0.045, 0.028, 0.022)):
            position = position + length * direction
            points.append(position.copy())
    return np.array(points)


def synthetic_keypoints(num_frames: int, intr: Intrinsics) -> np.ndarray:
    """(T, 2, 21, 4) keypoints of two moving hands projected with ``intr``."""
    out = []
    for t in range(num_frames):
        points = np.stack([hand_points(t, -1.0), hand_points(t, 1.0)]).reshape(-1, 3)
        out.append(from_uvd(intr.project_uvd(points).reshape(2, 21, 3), np.ones((2, 21), bool)))
    return np.stack(out)


def make_video(path: Path, num_frames: int) -> Path:
    """A 1280x720 textured clip, used only when ../shared/data is absent."""
    yy, xx = np.mgrid[0:720, 0:1280].astype(np.float32)
    with VideoWriter(path, 1280, 720, 30) as writer:
        for t in range(num_frames):
            frame = np.stack([120 + 80 * np.sin(xx / 90 + t / 9 + c) * np.cos(yy / 70 - c) for c in range(3)], -1)
            writer.write(np.clip(frame, 0, 255).astype(np.uint8))
    return path


def run_pipeline(video: Path, num_frames: int, out: Path, transform: FrameTransform,
                 keypoints: np.ndarray | None, intr: Intrinsics, style: OverlayStyle) -> tuple[float, float]:
    """Decode, transform, (draw,) encode ``num_frames`` frames; returns frames per wall-clock
    second and frames per CPU second of this process (all its threads)."""
    out_intr = transform.intrinsics(intr)
    start, cpu_start = time.perf_counter(), time.process_time()
    with VideoWriter(out, transform.width, transform.height, 30, VideoSettings()) as writer:
        for t, frame in enumerate(islice(iter_frames(video), num_frames)):
            image = transform.image(frame)
            if keypoints is not None:
                image = draw_overlay(image, transform.keypoints(keypoints[t]), out_intr, style)
            writer.write(image)
    return num_frames / (time.perf_counter() - start), num_frames / (time.process_time() - cpu_start)


def draw_only_ms(keypoints: np.ndarray, transform: FrameTransform, intr: Intrinsics,
                 style: OverlayStyle) -> float:
    out_intr = transform.intrinsics(intr)
    image = np.full((transform.height, transform.width, 3), 90, np.uint8)
    mapped = [transform.keypoints(k) for k in keypoints]
    start = time.perf_counter()
    for kp in mapped:
        draw_overlay(image, kp, out_intr, style)
    return 1000 * (time.perf_counter() - start) / len(mapped)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300, help="frames per run")
    parser.add_argument("--repeats", type=int, default=3, help="alternating runs of each pipeline")
    parser.add_argument("--no-write", action="store_true", help="do not update docs/benchmarks.md")
    args = parser.parse_args()
    cv2.setNumThreads(1)  # as in a worker process

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        video = VIDEO if VIDEO.is_file() else make_video(tmp / "source.mp4", args.frames)
        info = probe(video)
        num_frames = min(args.frames, info.num_frames)
        intr = Intrinsics.from_fov(info.width, info.height, 70.0)
        transform = FrameTransform.create("resize", info.width, info.height, SIZE, SIZE)
        keypoints = synthetic_keypoints(num_frames, intr)
        style = OverlayStyle()
        list(islice(iter_frames(video), 5))  # warm the decoder and the page cache
        floor, overlay = [], []
        for _ in range(args.repeats):
            floor.append(run_pipeline(video, num_frames, tmp / "floor.mp4", transform, None, intr, style))
            overlay.append(run_pipeline(video, num_frames, tmp / "overlay.mp4", transform, keypoints, intr, style))
        draw_ms = draw_only_ms(keypoints, transform, intr, style)

    floor_wall, floor_cpu = (max(x) for x in zip(*floor))
    overlay_wall, overlay_cpu = (max(x) for x in zip(*overlay))
    source = (f"`{VIDEO.relative_to(ROOT / '..')}`" if VIDEO.is_file() else "a generated clip")
    table = "\n".join([
        "## render-overlay",
        "",
        f"Source: {source}, {info.width}x{info.height} {info.codec}, first {num_frames} frames, two synthetic "
        f"hands (42 joints, 40 bones) per frame. Output {SIZE}x{SIZE} H.264 (crf {VideoSettings().crf}, "
        f"preset {VideoSettings().preset}, 1 encoder thread), plain resize. Best of {args.repeats} "
        "alternating runs; cv2 single-threaded, as in a worker. frames per CPU-second counts every "
        "thread of the process and is the steadier measure on a shared machine.",
        "",
        "| pipeline | frames/s (wall) | frames per CPU-second |",
        "|---|---|---|",
        f"| floor: decode + resize + encode | {floor_wall:.1f} | {floor_cpu:.1f} |",
        f"| overlay: decode + resize + draw_overlay + encode | {overlay_wall:.1f} | {overlay_cpu:.1f} |",
        f"| ratio overlay / floor (target >= 0.85) | {overlay_wall / floor_wall:.2f} | "
        f"**{overlay_cpu / floor_cpu:.2f}** |",
        "",
        f"draw_overlay alone: {draw_ms:.2f} ms/frame.",
        "",
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"OpenCV {cv2.__version__}. Run: `.venv/bin/python benchmarks/render_overlay.py`.",
    ])
    print(table)
    if not args.no_write:
        write_section("render_overlay", table)


if __name__ == "__main__":
    main()
