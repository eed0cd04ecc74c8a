"""``skelpipe lift-human``: human clips -> one human-dataset episode each, with metric 2.5-D hand
keypoints from a pluggable estimator and the two-stage metric lift.

Per clip (one worker job), one decode: a decoder thread, the estimator and an encoder thread
(the RGB video) run at once over bounded queues (:mod:`skelpipe.threads`). Each frame's
detections go to a :class:`~skelpipe.human.stream.StreamingLift`, which tracks hand identities
online and fits windows of at most ``FitWindow.frames`` frames (a shorter clip in one fit), and
the vector rows (keypoints, fit quality) are written as windows finish. Memory stays flat in
clip length.

Per frame the dataset also stores ``hand_fit.rmse_px`` (reprojection RMSE per coordinate, px)
and ``hand_fit.scale`` (metres per estimator unit), left then right; both 0 where the hand is
invalid.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..camera import Intrinsics, load_intrinsics
from ..dataset import DatasetSpec, Feature
from ..errors import BadConfig, BadInput
from ..execution import run_stage
from ..execution.work import EpisodeJob, JobResult, episode_work
from ..hashing import file_sha256, identity_key
from ..human.estimators import EstimatorOptions, create_estimator, estimator_resources
from ..human.estimators.base import HandDetection
from ..human.lift import LiftSettings
from ..human.stream import FitWindow, LiftedFrames, StreamingLift
from ..keypoints import KEYPOINTS_FEATURE, to_flat
from ..progress import echo, warn
from ..skeleton import HANDS, NUM_KEYPOINTS
from ..threads import prefetch
from ..video import VideoSettings, iter_frames, probe
from .configs import HandSize, LiftHumanConfig

STAGE = "lift-human"
FIT_RMSE_FEATURE = "hand_fit.rmse_px"
FIT_SCALE_FEATURE = "hand_fit.scale"
FRAMES_IN_FLIGHT = 4        # queue depth between the decoder, the estimator and the encoder (frames)
FIXTURE_CLIP = Path(__file__).resolve().parents[2] / "fixtures" / "human" / "hand_landmarker_test_video.mp4"


@dataclass(frozen=True)
class ClipJob:
    """Everything a worker needs for one clip (picklable)."""

    clip: Path
    clip_sha256: str
    fps: int
    size: tuple[int, int]            # stored (W, H), pixels
    original_size: tuple[int, int]   # clip (W, H), pixels
    intrinsics: Intrinsics           # of the stored frames
    intrinsics_source: str
    hand_size: HandSize
    estimator: str
    estimator_options: EstimatorOptions
    lift: LiftSettings
    task: str
    allow_empty: bool
    fit_window: FitWindow = FitWindow()


@dataclass(frozen=True)
class LiftHumanResult:
    """out: the dataset folder. episodes: one JobResult per clip (report: frames, detection rates,
    fit RMSE, timings in seconds; ``skipped`` when already done). packed: whether pack ran."""

    out: Path
    episodes: tuple[JobResult, ...]
    packed: bool


def dataset_spec(width: int, height: int, fps: int, video: VideoSettings) -> DatasetSpec:
    """The human dataset spec: keypoints + RGB, plus the per-frame fit quality columns."""
    return DatasetSpec(kind="human", fps=fps, image_width=width, image_height=height, robot_type="human",
                       extra_features=(Feature.vector(FIT_RMSE_FEATURE, HANDS, unit="px"),
                                       Feature.vector(FIT_SCALE_FEATURE, HANDS, unit="m per estimator unit")),
                       video=video)


def run_lift_human(cfg: LiftHumanConfig) -> LiftHumanResult:
    """Lift every clip (or this shard's) into ``cfg.out``, resuming finished episodes, and pack."""
    count = len(cfg.clips)
    mine = set(range(count) if cfg.shard is None else range(cfg.shard[0], count, cfg.shard[1]))
    planned = _plan(cfg, sorted(mine | {0}))  # clip 0 fixes the dataset's frame size and rate
    spec = dataset_spec(planned[0].size[0], planned[0].size[1], planned[0].fps, cfg.video)
    keys = _episode_keys(cfg.clips)
    # other shards' clips are only registered (episode order), never probed or hashed here
    jobs = [EpisodeJob(keys[i], _identity(planned[i]), planned[i]) if i in mine else EpisodeJob(keys[i], "", None)
            for i in range(count)]
    gpus = estimator_resources(cfg.estimator, cfg.estimator_options).gpus
    work = episode_work("lift-human", cfg.out, jobs, lift_clip, spec=spec, gpus=gpus)
    run = run_stage(work, cfg.executor, shard=cfg.shard, workers=cfg.workers, quiet=cfg.quiet)
    for r in run.results:
        if r.report.get("frames"):
            rep = r.report
            echo(f"{r.key}: {rep['frames']} frames, hands found left {rep['detected_fraction']['left']:.0%} "
                 f"right {rep['detected_fraction']['right']:.0%}, fit RMSE median {rep['rmse_px_median']:.2f} px",
                 cfg.quiet)
    if not run.submitted:
        made = sum(not r.skipped for r in run.results)
        echo(f"{cfg.out}: {made} clips lifted, {len(run.results) - made} up to date", cfg.quiet)
    return LiftHumanResult(Path(cfg.out), run.results, run.packed)


def demo_clip() -> Path:
    """The bundled human clip (fixtures/human, Apache-2.0; see its PROVENANCE.md)."""
    if not FIXTURE_CLIP.is_file():
        raise BadInput(FIXTURE_CLIP, "the bundled demo clip is missing from this checkout")
    return FIXTURE_CLIP


def lift_demo(out: Path, quiet: bool = True, hand_size_m: float = 0.18) -> LiftHumanResult:
    """Lift the bundled clip with MediaPipe and an assumed 69-degree FOV into ``out``."""
    return run_lift_human(LiftHumanConfig(clips=(demo_clip(),), out=Path(out), hand_size=HandSize(hand_size_m, hand_size_m),
                                          task="raise a hand", quiet=quiet))


# ---- planning (main process) --------------------------------------------------------------------

def _plan(cfg: LiftHumanConfig, indices: list[int]) -> dict[int, ClipJob]:
    """Probe and hash the clips ``indices`` (the first one fixes size and rate) -> {index: job}."""
    calib = load_intrinsics(cfg.intrinsics) if cfg.intrinsics is not None else None
    jobs: list[ClipJob] = []
    for clip in (cfg.clips[i] for i in indices):
        info = probe(clip)
        if info.num_frames <= 0:
            raise BadInput(clip, "video has no frames")
        if info.width < 2 or info.height < 2:
            raise BadInput(clip, f"video frames are {info.width}x{info.height}")
        fps = int(round(info.fps)) if info.fps > 0 else 0
        if fps <= 0:
            raise BadInput(clip, "video has no frame rate")
        if abs(info.fps - fps) > 0.01:
            warn(f"{clip}: {info.fps:.3f} frames/s stored as {fps} frames/s")
        size = (info.width - info.width % 2, info.height - info.height % 2)  # yuv420p needs even sizes
        if jobs and (fps != jobs[0].fps or (info.width, info.height) != jobs[0].original_size):
            raise BadInput(clip, f"{info.width}x{info.height} at {fps} frames/s, but "
                                 f"{jobs[0].clip.name} is {jobs[0].original_size[0]}x{jobs[0].original_size[1]} "
                                 f"at {jobs[0].fps} frames/s: lift clips of another camera into another dataset")
        if calib is not None:
            intr, source = _calibration_for(calib, cfg.intrinsics, info.width, info.height), \
                f"calibration:{Path(cfg.intrinsics).name}"
            intr = intr.cropped(0, 0, size[0], size[1])
        else:
            intr, source = Intrinsics.from_fov(size[0], size[1], cfg.fov_deg), f"assumed-fov:{cfg.fov_deg:g}"
        jobs.append(ClipJob(clip, file_sha256(clip), fps, size, (info.width, info.height), intr, source,
                            cfg.hand_size, cfg.estimator, cfg.estimator_options, cfg.lift, cfg.task,
                            cfg.allow_empty, cfg.fit_window))
    if calib is None:
        warn(f"no --intrinsics: assuming a pinhole with a {cfg.fov_deg:g} degree horizontal FOV; "
             "metric depth then scales with the FOV error")
    return dict(zip(indices, jobs))


def _calibration_for(calib: Intrinsics, path: Path | None, width: int, height: int) -> Intrinsics:
    if (calib.width, calib.height) == (width, height):
        return calib
    if abs(calib.width / calib.height - width / height) < 1e-3:
        return calib.resized(width, height)
    raise BadConfig(path, f"intrinsics: calibrated for {calib.width}x{calib.height}, the clip is {width}x{height} "
                          "(another aspect ratio)")


def _episode_keys(clips: tuple[Path, ...]) -> list[str]:
    keys: list[str] = []
    for clip in clips:
        base = "".join(c if c.isalnum() or c in "-_" else "-" for c in clip.stem).strip("-.") or "clip"
        key, n = base, 2
        while key in keys:
            key, n = f"{base}-{n}", n + 1
        keys.append(key)
    return keys


def _identity(job: ClipJob) -> str:
    inputs = [job.clip_sha256]
    opts = job.estimator_options
    if job.estimator == "replay":
        from ..human.estimators.replay import detections_file_for

        inputs.append(file_sha256(detections_file_for(job.clip, opts.detections)))
    config = {"estimator": job.estimator, "options": {"model": None if opts.model is None else
                                                      file_sha256(opts.model) if Path(opts.model).is_file()
                                                      else str(opts.model),
                                                      "num_hands": opts.num_hands,
                                                      "min_confidence": opts.min_confidence,
                                                      "extra": list(opts.extra)},
              "hand_size": asdict(job.hand_size), "intrinsics": job.intrinsics.to_json(),
              "intrinsics_source": job.intrinsics_source, "lift": asdict(job.lift), "task": job.task,
              "allow_empty": job.allow_empty, "size": job.size, "fps": job.fps}
    if job.fit_window != FitWindow():  # the default window keeps the identities of earlier versions
        config["fit_window"] = asdict(job.fit_window)
    return identity_key(inputs, config, STAGE)


# ---- the worker -----------------------------------------------------------------------------------

def _stored_frames(job: ClipJob):
    """Decode the clip as stored frames: (H, W, 3) uint8 contiguous, cropped to the even size."""
    w, h = job.size
    for frame in iter_frames(job.clip):
        if frame.shape[1] != w or frame.shape[0] != h:
            frame = np.ascontiguousarray(frame[:h, :w])
        yield frame


def detect_clip(job: ClipJob, on_frame: Callable[[np.ndarray], None] | None = None,
                on_detections: Callable[[list[HandDetection]], None] | None = None
                ) -> tuple[int, dict[str, Any], dict[str, float]]:
    """Decode (in a prefetch thread) and run the estimator on every frame; each decoded frame is
    handed to ``on_frame`` (the encoder thread) and its detections to ``on_detections``. Returns
    (frames, estimator facts, seconds: decode_wait_s = time the estimator waited for the decoder,
    encode_wait_s = for room in the encoder's queue, estimator_s). Memory: the frames in flight."""
    estimator = create_estimator(job.estimator, job.estimator_options, job.clip)
    timing = {"decode_wait_s": 0.0, "estimator_s": 0.0, "encode_wait_s": 0.0}
    frames = 0
    try:
        t0 = time.perf_counter()
        for index, frame in enumerate(prefetch(_stored_frames(job), FRAMES_IN_FLIGHT, "decode")):
            t1 = time.perf_counter()
            timing["decode_wait_s"] += t1 - t0
            if on_frame is not None:
                on_frame(frame)
            t2 = time.perf_counter()
            timing["encode_wait_s"] += t2 - t1
            detections = list(estimator.detect(frame, index, index / job.fps))
            timing["estimator_s"] += time.perf_counter() - t2
            frames += 1
            if on_detections is not None:
                on_detections(detections)
            t0 = time.perf_counter()
        facts = estimator.describe()
    finally:
        estimator.close()
    return frames, facts, timing


def lift_clip(writer, job: ClipJob) -> dict[str, Any]:
    """Worker: one clip -> one episode (see the module docstring). Returns a small report.

    One decode: decoding, the estimator and the H.264 encode of the RGB frames (the writer's
    encoder thread) run in three threads over bounded queues; the estimator's thread also tracks
    and fits (a window at a time) and writes the vector rows as they become final."""
    writer.set_task(job.task)
    lifter = StreamingLift(job.intrinsics, job.hand_size.per_slot(), job.lift, job.fit_window)
    valid_count = np.zeros(2, dtype=np.int64)
    fit_rmse: list[np.ndarray] = []                   # 8 bytes per lifted hand-frame, for the report
    timing = {"lift_s": 0.0, "write_vectors_s": 0.0}

    def write(batches: list[LiftedFrames]) -> None:
        t0 = time.perf_counter()
        for rows in batches:
            for i in range(len(rows)):
                writer.add_vectors({KEYPOINTS_FEATURE: to_flat(rows.keypoints[i]), FIT_RMSE_FEATURE: rows.rmse_px[i],
                                    FIT_SCALE_FEATURE: rows.scale[i]})
            valid_count[:] += (rows.keypoints[..., 0, 3] > 0.5).sum(0)
            fit_rmse.append(rows.fit_rmse_px[np.isfinite(rows.fit_rmse_px)])
        timing["write_vectors_s"] += time.perf_counter() - t0

    def lift(detections: list[HandDetection]) -> None:
        t0 = time.perf_counter()
        batches = lifter.add(detections)
        timing["lift_s"] += time.perf_counter() - t0
        write(batches)

    num, facts, detect_timing = detect_clip(job, on_frame=writer.add_image, on_detections=lift)
    if num == 0:
        raise BadInput(job.clip, "video has no decodable frames")
    t0 = time.perf_counter()
    batches = lifter.finish()
    timing["lift_s"] += time.perf_counter() - t0
    write(batches)
    if not valid_count.any() and not job.allow_empty:
        raise BadInput(job.clip, f"no hands found in any of its {num} frames (pass --allow-empty to keep "
                                 "it as an all-invalid episode)")
    ok_rmse = np.concatenate(fit_rmse)
    report = {
        "frames": num,
        "detected_fraction": {h: float(valid_count[s] / num) for s, h in enumerate(HANDS)},
        # rounded to 1e-6 px: the last float64 digits depend on the solver's rounding, not the data
        "rmse_px_median": round(float(np.median(ok_rmse)), 6) if len(ok_rmse) else 0.0,
        "rmse_px_p95": round(float(np.percentile(ok_rmse, 95)), 6) if len(ok_rmse) else 0.0,
        "hand_swaps": list(lifter.tracker.swaps),
        "timing_s": {k: round(v, 4) for k, v in {**detect_timing, **timing}.items()},
    }
    writer.meta.update({
        "source": str(job.clip), "sha256": job.clip_sha256, "kind": "human",
        "intrinsics": job.intrinsics.to_json(), "intrinsics_source": job.intrinsics_source,
        "extrinsics": None, "original_image_size": list(job.original_size),
        "frame_transform": {"kind": "identity" if job.size == job.original_size else "crop",
                            "source_size": list(job.original_size), "size": list(job.size),
                            "crop_xywh": None if job.size == job.original_size else [0, 0, *job.size]},
        "keypoint_quality": [["estimated"] * NUM_KEYPOINTS for _ in HANDS],
        "hand_size_m": asdict(job.hand_size), "hand_length_definition": "wrist->middle MCP->PIP->DIP->tip bone chain",
        "estimator": facts, "lift_settings": asdict(job.lift),
        # wall-clock timings stay out of the dataset (they differ run to run): only in the returned report
        "lift_report": {k: v for k, v in report.items() if k != "timing_s"},
    })
    if lifter.windows > 1:  # a clip longer than the window: fitted in overlapping windows
        writer.meta["fit_window"] = {**asdict(job.fit_window), "windows": lifter.windows}
    json.dumps(writer.meta)  # fail here, not at commit, if something is not json-able
    return report


__all__ = ["HandSize", "LiftHumanConfig", "LiftHumanResult", "ClipJob", "run_lift_human", "demo_clip", "lift_demo",
           "lift_clip", "detect_clip", "dataset_spec"]
