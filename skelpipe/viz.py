"""Rerun logging of datasets (``skelpipe view``) and of predictions.

Entity layout of one episode's recording::

    world                          RIGHT_HAND_Z_UP is not assumed: everything is camera-centred
    world/camera                   camera frame (OpenCV RDF); the AnnotationContext (labels, bones)
                                   that both the 2-D and the 3-D keypoints find
    world/camera/keypoints         3-D keypoints (Points3D, metres, camera frame)
    world/camera/image             Pinhole (K, resolution: no distortion); RGB AssetVideo +
                                   VideoFrameReference
    world/camera/image/skeleton    2-D skeletons (Points2D, pixels) as stored: on the recorded,
                                   distorted image
    world/camera/image/skeleton_undistorted
                                   only with lens distortion: the same points undistorted, where
                                   the Pinhole projects the 3-D keypoints
    overlay                        the overlay video, if the dataset has one
    series/<feature>/<name>        time series of observation.state and action (Scalars)

Timelines: ``frame_index`` (sequence) and ``time`` (duration, seconds = frame_index / fps).
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from .camera import Intrinsics
from .dataset.reader import DatasetReader
from .dataset.schema import OVERLAY_FEATURE, RGB_FEATURE, WORK_DIR
from .errors import BadConfig
from .progress import echo, warn
from .skeleton import BONES, HANDS, KEYPOINT_NAMES, NUM_KEYPOINTS, colour_table

IMAGE_ENTITY = "world/camera/image"
CAMERA_ENTITY = "world/camera"
#: Field of view assumed where a dataset has no intrinsics (no meta/skelpipe.json), degrees.
FALLBACK_FOV_DEG = 60.0


def annotation_context() -> rr.AnnotationContext:
    """One class per hand (0 left, 1 right) with the 21 keypoint names and the 20 bones."""
    colours = colour_table()
    classes = []
    for h, hand in enumerate(HANDS):
        classes.append(rr.ClassDescription(
            info=rr.AnnotationInfo(id=h, label=f"{hand} hand", color=tuple(int(c) for c in colours[h, 9])),
            keypoint_annotations=[rr.AnnotationInfo(id=k, label=name, color=tuple(int(c) for c in colours[h, k]))
                                  for k, name in enumerate(KEYPOINT_NAMES)],
            keypoint_connections=list(BONES)))
    return rr.AnnotationContext(classes)


def _time_columns(frames: np.ndarray, fps: int) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("frame_index", sequence=frames),
            rr.TimeColumn("time", duration=frames.astype(np.float64) / fps)]


def log_keypoints(rec: rr.RecordingStream, keypoints: np.ndarray, intr: Intrinsics, fps: int,
                  image_entity: str = IMAGE_ENTITY, camera_entity: str | None = CAMERA_ENTITY,
                  first_frame: int = 0) -> None:
    """Log (T, 2, 21, 4) keypoints column-wise: 2-D skeletons in pixels under ``image_entity``
    (``skeleton``: as stored, distorted like the image) and 3-D camera-frame points (metres) under
    ``camera_entity``; with lens distortion also ``skeleton_undistorted``, the pinhole projection
    of the 3-D points (what Rerun draws them at). Invalid points are skipped."""
    kp = np.asarray(keypoints, dtype=np.float64)
    T = kp.shape[0]
    frames = np.arange(first_frame, first_frame + T)
    valid = kp[..., 3] > 0.5                                              # (T, 2, 21)
    hand_ids = np.broadcast_to(np.arange(2)[None, :, None], valid.shape)
    kp_ids = np.broadcast_to(np.arange(NUM_KEYPOINTS)[None, None, :], valid.shape)
    counts = valid.reshape(T, -1).sum(1)
    px = np.stack([kp[..., 0] * intr.width, kp[..., 1] * intr.height], axis=-1)[valid]   # (N, 2)
    rr.send_columns(f"{image_entity}/skeleton", indexes=_time_columns(frames, fps),
                    columns=rr.Points2D.columns(positions=px, class_ids=hand_ids[valid],
                                                keypoint_ids=kp_ids[valid]).partition(counts),
                    recording=rec)
    if camera_entity is not None:
        pts = intr.unproject(px, kp[..., 2][valid]) if len(px) else np.zeros((0, 3))
        rr.send_columns(f"{camera_entity}/keypoints", indexes=_time_columns(frames, fps),
                        columns=rr.Points3D.columns(positions=pts, class_ids=hand_ids[valid],
                                                    keypoint_ids=kp_ids[valid]).partition(counts),
                        recording=rec)
        if intr.dist and any(intr.dist):
            with np.errstate(divide="ignore", invalid="ignore"):
                pin = (intr.K @ pts.T).T
                pin = pin[:, :2] / pin[:, 2:3] if len(pts) else np.zeros((0, 2))
            rr.send_columns(f"{image_entity}/skeleton_undistorted", indexes=_time_columns(frames, fps),
                            columns=rr.Points2D.columns(positions=pin, class_ids=hand_ids[valid],
                                                        keypoint_ids=kp_ids[valid]).partition(counts),
                            recording=rec)


def log_series(rec: rr.RecordingStream, entity: str, values: np.ndarray, names: Sequence[str] | None,
               fps: int, first_frame: int = 0) -> None:
    """Log a (T, D) series as D named Scalars lines under ``entity``."""
    values = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    names = list(names) if names else [str(i) for i in range(values.shape[1])]
    rec.log(entity, rr.SeriesLines(names=names), static=True)
    frames = np.arange(first_frame, first_frame + len(values))
    rr.send_columns(entity, indexes=_time_columns(frames, fps),
                    columns=rr.Scalars.columns(scalars=values), recording=rec)


def _log_video(rec: rr.RecordingStream, entity: str, path: Path, first: int, count: int, fps: int) -> None:
    rec.log(entity, rr.AssetVideo(path=path), static=True)
    frames = np.arange(count)
    nanos = ((first + frames) * 1_000_000_000) // fps
    rr.send_columns(entity, indexes=_time_columns(frames, fps),
                    columns=rr.VideoFrameReference.columns_nanos(nanos), recording=rec)


def _episode_video(reader: DatasetReader, ep: int, key: str) -> tuple[Path, int]:
    """Prefer the episode's own mp4 in the work area (small asset); else the packed file + offset."""
    eps = reader.skelpipe.get("episodes", [])
    if ep < len(eps):
        own = reader.root / WORK_DIR / "episodes" / eps[ep]["key"] / f"{key}.mp4"
        if own.is_file():
            return own, 0
    first, _ = reader.video_window(ep, key)
    return reader.video_file(ep, key), first


def log_episode(rec: rr.RecordingStream, reader: DatasetReader, ep: int) -> None:
    """Everything of one episode: videos, Pinhole, skeletons, 3-D keypoints, state and action."""
    fps = reader.fps
    length = int(reader.episodes[ep]["length"])
    intr = reader.intrinsics(ep)
    feats = reader.info["features"]
    if intr is None:
        h, w = feats[RGB_FEATURE]["shape"][:2]
        intr = Intrinsics.from_fov(w, h, FALLBACK_FOV_DEG)
    rec.log("world", rr.ViewCoordinates.RDF, static=True)
    rec.log(CAMERA_ENTITY, annotation_context(), static=True)  # above both 2-D and 3-D points
    rec.log(IMAGE_ENTITY, rr.Pinhole(image_from_camera=intr.K, resolution=[intr.width, intr.height],
                                     camera_xyz=rr.ViewCoordinates.RDF), static=True)
    if RGB_FEATURE in reader.video_keys:
        path, first = _episode_video(reader, ep, RGB_FEATURE)
        _log_video(rec, f"{IMAGE_ENTITY}/rgb", path, first, length, fps)
    if OVERLAY_FEATURE in reader.video_keys:
        path, first = _episode_video(reader, ep, OVERLAY_FEATURE)
        _log_video(rec, "overlay", path, first, length, fps)
    log_keypoints(rec, reader.keypoints(ep), intr, fps)
    for key in ("observation.state", "action"):
        if key in feats:
            log_series(rec, f"series/{key}", reader.column(ep, key), feats[key].get("names"), fps)


def has_display() -> bool:
    """Whether a native viewer window can open (on Linux: $DISPLAY or $WAYLAND_DISPLAY set)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def view(root: str | Path, episode: int | None = None, out: str | Path | None = None,
         web: bool = False, web_port: int = 9090) -> list[Path]:
    """Log one episode (or all, one recording each) to ``out`` (.rrd), to Rerun's web viewer
    (``web``: served on http://localhost:``web_port`` until Ctrl-C) or to a
    spawned native viewer (needs a display: BadConfig without one).

    With several episodes and ``out`` given, ``out`` is a folder or ``name.rrd`` becomes
    ``name_episode_000003.rrd``. Returns the files written.
    """
    if out is None and not web and not has_display():
        raise BadConfig(None, "no display to open the Rerun viewer on ($DISPLAY and $WAYLAND_DISPLAY are "
                              "unset): write a recording with -o out.rrd, or serve the web viewer with --web")
    reader = DatasetReader(root)
    episodes = [episode] if episode is not None else list(range(reader.num_episodes))
    if not (Path(root) / "meta" / "skelpipe.json").is_file():
        warn(f"{root}: no meta/skelpipe.json (not written by skelpipe, or edited by another tool): no camera "
             f"intrinsics, the 3-D keypoints assume a {FALLBACK_FOV_DEG:g} deg horizontal field of view")
    written: list[Path] = []
    grpc_url = None
    streams = []
    for ep in episodes:
        rec = rr.RecordingStream("skelpipe", recording_id=f"{Path(root).name}_episode_{ep:06d}")
        if out is not None:
            out = Path(out)
            if len(episodes) == 1 and out.suffix == ".rrd":
                path = out
            elif out.suffix == ".rrd":
                path = out.with_name(f"{out.stem}_episode_{ep:06d}.rrd")
            else:
                out.mkdir(parents=True, exist_ok=True)
                path = out / f"episode_{ep:06d}.rrd"
            path.parent.mkdir(parents=True, exist_ok=True)
            rec.save(str(path))
            written.append(path)
        elif web:
            if grpc_url is None:
                grpc_url = rec.serve_grpc(grpc_port=_free_port())
            else:
                rec.connect_grpc(grpc_url)
        else:
            rec.spawn()
        log_episode(rec, reader, ep)
        rec.flush()
        if web and out is None:
            streams.append(rec)  # the first one owns the gRPC server: keep them all open
        else:
            rec.disconnect()
    if streams:
        try:
            serve_until_interrupted(lambda: rr.serve_web_viewer(web_port=web_port, open_browser=False,
                                                                connect_to=grpc_url),
                                    f"Rerun web viewer: http://localhost:{web_port}/?url={grpc_url}  (Ctrl-C to stop)")
        finally:
            for rec in streams:
                rec.disconnect()
    return written


def serve_until_interrupted(start, ready: str) -> None:
    """Run ``start()``, print ``ready`` and wait until Ctrl-C (SIGINT) or SIGTERM: the normal end of
    ``view --web``, so the command then exits 0 (a Ctrl-C before ``ready``, while the episodes
    are logged, is an interruption: exit 130). The handlers are installed before ``ready`` is
    printed, so a signal sent as soon as the line appears (as a script or test does) can never
    land between the two and escape as KeyboardInterrupt."""
    stop = threading.Event()
    handlers = {sig: signal.signal(sig, lambda signum, frame: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        start()
        echo(ready)
        while not stop.wait(0.5):
            pass
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)


def log_prediction(res, rrd: Path, reader: DatasetReader, episode: int, fps: float) -> None:
    """A ``skelwam_model`` PredictResult (``pred``) beside ground truth (``gt``): skeletons on the camera image, 3-D points
    (when the run predicts keypoints), video frames (``overlay/`` or ``rgb/``) and action series,
    on ``frame_index`` (control steps at ``fps``) / ``time`` timelines."""
    video = video_name(res.video_feature)
    intr = reader.intrinsics(episode)
    if intr is None:
        h, w = reader.info["features"]["observation.images.rgb"]["shape"][:2]
        intr = Intrinsics.from_fov(w, h, 60.0)
    rec = rr.RecordingStream("skelwam-predict", recording_id=rrd.stem)
    rec.save(str(rrd))
    rec.log("world", rr.ViewCoordinates.RDF, static=True)
    rec.log(IMAGE_ENTITY, annotation_context(), static=True)
    rec.log(IMAGE_ENTITY, rr.Pinhole(image_from_camera=intr.K, resolution=[intr.width, intr.height],
                                     camera_xyz=rr.ViewCoordinates.RDF), static=True)
    for i, f in enumerate(res.keypoint_frames.tolist()):
        rec.set_time("frame_index", sequence=f)
        rec.set_time("time", duration=f / fps)
        rec.log(f"{video}/pred", rr.Image(res.video[i]))
        if res.gt_keypoint_valid[i]:
            rec.log(f"{video}/gt", rr.Image(res.gt_video[i]))
        for name, kp, ok in (("pred", None if res.keypoints is None else res.keypoints[i], res.keypoints is not None),
                             ("gt", res.gt_keypoints[i], res.gt_keypoint_valid[i])):
            if ok:
                log_keypoints(rec, kp[None], intr, fps, image_entity=f"{IMAGE_ENTITY}/{name}",
                              camera_entity=f"{CAMERA_ENTITY}/{name}", first_frame=f)
    first = int(res.action_frames[0])
    log_series(rec, "series/action/pred", res.actions, res.action_names, fps, first_frame=first)
    if res.gt_actions is not None and res.gt_action_valid.any():
        n = int(res.gt_action_valid.sum())
        log_series(rec, "series/action/gt", res.gt_actions[:n], res.action_names, fps, first_frame=first)
    rec.flush()
    rec.disconnect()




def video_name(feature: str) -> str:
    """``observation.images.overlay`` -> ``overlay`` (file suffix and Rerun entity)."""
    return feature.rsplit(".", 1)[-1]
