"""``skelpipe render-overlay``: add the skeleton-overlay video to every episode of a dataset.

For each finished episode the stored RGB frames are decoded one at a time, mapped to the output
size by the frame transform (default: a plain resize of the whole frame), the episode's 2.5-D
keypoints are drawn with :func:`skelpipe.overlay.draw_overlay`, and the frames are encoded as
the video feature ``observation.images.overlay``; then the dataset is repacked atomically.

Each episode's overlay has an identity (episode identity + overlay settings + skelpipe version):
a rerun skips episodes whose overlay is up to date. The episode metadata gains ``overlay``:
the frame transform, the overlay-frame intrinsics, the style and the identity.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import zip_longest
from pathlib import Path
from typing import Any

import av
import numpy as np

from ..camera import Intrinsics
from ..dataset.files import iter_episode_batches
from ..dataset.reader import DatasetReader
from ..dataset.schema import OVERLAY_FEATURE, RGB_FEATURE
from ..dataset.work import Dataset
from ..errors import BadDataset, BadInput
from ..execution import run_stage
from ..execution.work import StageWork
from ..hashing import identity_key
from ..keypoints import FLAT_SIZE, KEYPOINTS_FEATURE, from_flat
from ..overlay import (
    FrameTransform,
    OverlayStyle,
    draw_overlay,
    plan_overlay,
    render_overlay_frames,
)
from ..progress import echo
from ..video import iter_frames
from .configs import RenderOverlayConfig

STAGE = "render_overlay"
#: Key of the overlay record inside each episode's metadata.
META_KEY = "overlay"


@dataclass(frozen=True)
class RenderOverlayResult:
    """What the stage did. frames: overlay frames encoded in this run."""

    dataset: Path
    episodes: int
    rendered: int
    skipped: int
    frames: int
    width: int
    height: int
    frame_transform: str
    packed: bool
    reports: tuple[dict, ...] = field(default_factory=tuple)


@dataclass(frozen=True)
class _EpisodeTask:
    key: str
    identity: str
    meta: dict[str, Any]  # the overlay record written into the episode metadata


def run_render_overlay(cfg: RenderOverlayConfig) -> RenderOverlayResult:
    """Render overlays for every finished episode of ``cfg.dataset`` (or this shard's) and repack."""
    style = cfg.checked_style()
    ds = Dataset.open(cfg.dataset)
    with ds.lock(shared=True):
        keys = ds.done_keys()
        if not keys:
            raise BadDataset(ds.root, "has no finished episodes to draw overlays on")
        tasks = [_plan_episode(ds, key, cfg, style) for key in keys]
    work = StageWork("render-overlay", str(ds.root), tuple(tasks), render_episode,
                     functools.partial(_overlay_done, force=cfg.force), _declare_overlay, initializer=_init_worker)
    run = run_stage(work, cfg.executor, shard=cfg.shard, workers=cfg.workers, quiet=cfg.quiet)
    made = {r.key for r in run.results if not r.skipped}
    frames = sum(ds.record(t.key)["length"] for t in tasks if t.key in made)
    if not run.submitted:
        echo(f"{ds.root}: overlays {cfg.width}x{cfg.height} ({cfg.frame_transform}): {len(made)} rendered, "
             f"{len(run.results) - len(made)} up to date", cfg.quiet)
    return RenderOverlayResult(ds.root, len(run.results), len(made), len(run.results) - len(made), frames,
                               cfg.width, cfg.height, cfg.frame_transform, run.packed,
                               tuple(r.report for r in run.results if r.report))


def _overlay_done(ds: Dataset, task: _EpisodeTask, force: bool = False) -> bool:
    """Whether the overlay of ``task`` is finished under its identity; never with ``force`` (so a
    resumed ``--force`` run renders every episode of its ranks again)."""
    return not force and _is_up_to_date(ds, task)


def _declare_overlay(ds: Dataset) -> None:
    ds.add_video_feature(OVERLAY_FEATURE)


# ---- planning ----------------------------------------------------------------------------

def _episode_intrinsics(ds: Dataset, key: str, record: dict[str, Any]) -> Intrinsics:
    obj = record.get("meta", {}).get("intrinsics")
    where = ds.episode_dir(key) / "episode.json"
    if not obj:
        raise BadDataset(where, "meta.intrinsics: missing; the overlay sizes markers by focal "
                                "length over depth, so every episode needs its camera intrinsics")
    try:
        intr = Intrinsics.from_json(obj)
    except (KeyError, TypeError, ValueError) as exc:
        raise BadDataset(where, f"meta.intrinsics: unusable ({exc})") from None
    if (intr.width, intr.height) != (ds.spec.image_width, ds.spec.image_height):
        raise BadDataset(where, f"meta.intrinsics: for {intr.width}x{intr.height} frames, but the "
                                f"dataset stores {ds.spec.image_width}x{ds.spec.image_height}")
    return intr


def _plan_episode(ds: Dataset, key: str, cfg: RenderOverlayConfig, style: OverlayStyle) -> _EpisodeTask:
    record = ds.record(key)
    intr = _episode_intrinsics(ds, key, record)
    transform = FrameTransform.create(cfg.frame_transform, ds.spec.image_width, ds.spec.image_height,
                                      cfg.width, cfg.height)
    settings = {"feature": OVERLAY_FEATURE, "frame_transform": transform.to_json(),
                "style": cfg.style, "style_params": style.to_json(), "video": ds.spec.video.to_json()}
    identity = identity_key([record["identity"]], settings | {"intrinsics": intr.to_json()}, STAGE)
    meta = settings | {"intrinsics": transform.intrinsics(intr).to_json(), "identity": identity}
    return _EpisodeTask(key, identity, meta)


def _is_up_to_date(ds: Dataset, task: _EpisodeTask) -> bool:
    return (ds.video_identity(task.key, OVERLAY_FEATURE) == task.identity
            and ds.video_path(task.key, OVERLAY_FEATURE).is_file())


# ---- rendering ---------------------------------------------------------------------------

def _init_worker() -> None:
    import cv2

    cv2.setNumThreads(1)


def render_episode(root: str, task: _EpisodeTask) -> dict:
    """Render and encode one episode's overlay (a top-level function, so it runs in workers)."""
    ds = Dataset.open(root)
    record = ds.record(task.key)
    transform = FrameTransform.from_json(task.meta["frame_transform"])
    style = OverlayStyle(**task.meta["style_params"])
    intr = _episode_intrinsics(ds, task.key, record)
    frames = iter_frames(ds.video_path(task.key, RGB_FEATURE))
    overlays = _render_stream(frames, iter_episode_keypoints(ds, task.key), intr, transform, style,
                              ds.episode_dir(task.key))
    try:
        count = ds.add_video(task.key, OVERLAY_FEATURE, overlays, task.identity,
                             width=transform.width, height=transform.height, meta={META_KEY: task.meta})
    except ValueError as exc:
        raise BadDataset(ds.episode_dir(task.key), str(exc)) from None
    except av.error.FFmpegError as exc:
        raise BadInput(ds.video_path(task.key, RGB_FEATURE),
                       f"RGB video unreadable mid-stream ({exc.__class__.__name__})") from None
    return {"key": task.key, "frames": count, "identity": task.identity}


def _render_stream(frames: Iterator[np.ndarray], keypoints: Iterator[np.ndarray], intr: Intrinsics,
                   transform: FrameTransform, style: OverlayStyle, where: Path) -> Iterator[np.ndarray]:
    """Overlay frames, insisting that video and keypoints have the same number of frames."""
    out_intr = transform.intrinsics(intr)
    sentinel = object()
    for frame, kp in zip_longest(frames, keypoints, fillvalue=sentinel):
        if frame is sentinel or kp is sentinel:
            raise BadDataset(where, "the RGB video and the keypoint rows have different frame counts")
        yield draw_overlay(transform.image(frame), transform.keypoints(kp), out_intr, style)


def iter_episode_keypoints(ds: Dataset, key: str) -> Iterator[np.ndarray]:
    """Stream a work-area episode's keypoints, one (2, 21, 4) float32 array per frame."""
    for batch in iter_episode_batches(ds, key):
        column = batch.column(batch.schema.get_field_index(KEYPOINTS_FEATURE))
        flat = column.flatten().to_numpy(zero_copy_only=False).reshape(-1, FLAT_SIZE)
        yield from from_flat(flat)


# ---- checking ----------------------------------------------------------------------------

#: BT.601 luma weights (the matrix libx264 uses for yuv420p by default), for PSNR-Y.
_LUMA = np.array([0.299, 0.587, 0.114])


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """Peak signal-to-noise ratio in dB of two uint8 images over all channels (inf if identical)."""
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return math.inf if mse == 0 else 10.0 * math.log10(255.0 ** 2 / mse)


def psnr_luma(a: np.ndarray, b: np.ndarray) -> float:
    """PSNR in dB of the luma (BT.601 Y) of two (H, W, 3) uint8 RGB images: the codec's own
    tolerance, without the chroma subsampling of yuv420p."""
    mse = float(np.mean(((a.astype(np.float64) - b.astype(np.float64)) @ _LUMA) ** 2))
    return math.inf if mse == 0 else 10.0 * math.log10(255.0 ** 2 / mse)


@dataclass
class OverlayReport:
    """What :func:`verify_overlay` found. psnr_y_db, psnr_rgb_db: per episode, the worst frame."""

    problems: list[str] = field(default_factory=list)
    psnr_y_db: list[float] = field(default_factory=list)
    psnr_rgb_db: list[float] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def verify_overlay(root: str | Path, min_psnr_db: float = 35.0, min_rgb_psnr_db: float = 27.0,
                   colour_tolerance: int = 48) -> OverlayReport:
    """Check the overlay of a packed dataset against a fresh rendering.

    Per episode: the overlay metadata is present; the overlay video has exactly one frame per
    dataset frame; every decoded overlay frame is within ``min_psnr_db`` (luma PSNR) and
    ``min_rgb_psnr_db`` (RGB PSNR, which also counts yuv420p's chroma subsampling) of
    ``draw_overlay`` applied to the decoded RGB frame; where the topmost element is a joint
    marker of radius >= 4 px, the decoded pixel at its centre is within ``colour_tolerance``
    of that keypoint's colour.
    """
    report = OverlayReport()
    problems = report.problems
    reader = DatasetReader(root)
    feature = reader.info["features"].get(OVERLAY_FEATURE)
    if feature is None:
        problems.append(f"meta/info.json: no {OVERLAY_FEATURE} feature")
        return report
    for ep in range(reader.num_episodes):
        meta = reader.episode_meta(ep).get(META_KEY)
        if not meta:
            problems.append(f"episode {ep}: no {META_KEY!r} metadata")
            continue
        transform = FrameTransform.from_json(meta["frame_transform"])
        style = OverlayStyle(**meta["style_params"])
        out_intr = Intrinsics.from_json(meta["intrinsics"])
        if list(feature["shape"]) != [transform.height, transform.width, 3]:
            problems.append(f"episode {ep}: feature shape {feature['shape']} but the overlay is "
                            f"{transform.width}x{transform.height}")
        row = reader.episodes[ep]
        length = int(row["length"])
        span = row[f"videos/{OVERLAY_FEATURE}/to_timestamp"] - row[f"videos/{OVERLAY_FEATURE}/from_timestamp"]
        if round(span * reader.fps) != length:
            problems.append(f"episode {ep}: overlay window holds {span * reader.fps:.2f} frames, episode has {length}")
        keypoints = reader.keypoints(ep)
        expected = render_overlay_frames(reader.iter_video(ep, RGB_FEATURE), keypoints,
                                         reader.intrinsics(ep), transform, style)
        decoded = reader.iter_video(ep, OVERLAY_FEATURE)
        count, worst_y, worst_rgb = 0, math.inf, math.inf
        for t, (want, got) in enumerate(zip_longest(expected, decoded)):
            if want is None or got is None:
                problems.append(f"episode {ep}: overlay and RGB decode to different frame counts")
                break
            count += 1
            worst_y = min(worst_y, psnr_luma(want, got))
            worst_rgb = min(worst_rgb, psnr(want, got))
            plan = plan_overlay(transform.keypoints(keypoints[t]), out_intr, style)
            if len(plan.kind) and plan.kind[-1] == 1 and plan.size_start[-1] >= 4:
                x, y = (int(round(c)) for c in plan.start[-1])
                patch = got[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2].reshape(-1, 3).mean(axis=0)
                if np.abs(patch - plan.colour[-1]).max() > colour_tolerance:
                    problems.append(f"episode {ep} frame {t}: marker at ({x}, {y}) is {patch.round()}, "
                                    f"expected {plan.colour[-1].tolist()}")
        report.psnr_y_db.append(worst_y)
        report.psnr_rgb_db.append(worst_rgb)
        if count != length:
            problems.append(f"episode {ep}: {count} overlay frames for {length} dataset frames")
        if worst_y < min_psnr_db:
            problems.append(f"episode {ep}: decoded overlay luma PSNR {worst_y:.1f} dB < {min_psnr_db} dB")
        if worst_rgb < min_rgb_psnr_db:
            problems.append(f"episode {ep}: decoded overlay RGB PSNR {worst_rgb:.1f} dB < {min_rgb_psnr_db} dB")
    return report


def assert_overlay_correct(root: str | Path, min_psnr_db: float = 35.0,
                           min_rgb_psnr_db: float = 27.0) -> OverlayReport:
    """Raise AssertionError listing every problem :func:`verify_overlay` finds (for tests)."""
    report = verify_overlay(root, min_psnr_db, min_rgb_psnr_db)
    assert report.ok, "overlay problems:\n" + "\n".join(report.problems)
    return report
