"""A tiny synthetic dataset written through the library API (tests, benchmarks, the bare demo).

Two hands move on circles in front of a 64 x 48 camera; frames are flat colours that change
with time so decoded frames can be matched to their index.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .camera import Intrinsics
from .dataset.schema import RGB_FEATURE, DatasetSpec, Feature
from .dataset.work import Dataset, EpisodeWriter
from .execution import run_jobs
from .execution.work import EpisodeJob
from .hashing import identity_key
from .keypoints import from_uvd, to_flat

WIDTH, HEIGHT, FPS = 64, 48, 30
INTRINSICS = Intrinsics(60.0, 60.0, 31.5, 23.5, WIDTH, HEIGHT)
STATE_NAMES = ("joint_a", "joint_b", "joint_c")


def synthetic_spec() -> DatasetSpec:
    return DatasetSpec(kind="robot", fps=FPS, image_width=WIDTH, image_height=HEIGHT, robot_type="synthetic",
                       extra_features=(Feature.vector("observation.state", STATE_NAMES, unit="rad"),))


@dataclass(frozen=True)
class SyntheticEpisode:
    """frames: episode length; seed: varies the motion; task: the task string."""

    frames: int
    seed: int
    task: str = "wave both hands"


def synthetic_keypoints(frames: int, seed: int) -> np.ndarray:
    """(T, 2, 21, 4) canonical keypoints: hands 0.5-0.8 m away, some points out of frame."""
    rng = np.random.default_rng(seed)
    offsets = rng.normal(0, 0.02, size=(2, 21, 3))
    t = np.arange(frames)[:, None, None] / FPS
    centre = np.array([[-0.1, 0.0, 0.6], [0.1, 0.0, 0.65]])[None, :, None, :]
    wobble = 0.05 * np.stack([np.cos(t + seed), np.sin(t + seed), 0.2 * np.sin(2 * t)], axis=-1)
    pts = centre + offsets[None] + wobble                                         # (T, 2, 21, 3)
    uvd = INTRINSICS.project_uvd(pts.reshape(-1, 3)).reshape(frames, 2, 21, 3)
    valid = np.ones((frames, 2, 21), dtype=bool)
    valid[:, 0, 17:] = False                                                       # a missing little finger
    return from_uvd(uvd, valid)


def write_synthetic_episode(writer: EpisodeWriter, ep: SyntheticEpisode) -> dict:
    kp = synthetic_keypoints(ep.frames, ep.seed)
    writer.set_task(ep.task)
    for i in range(ep.frames):
        rgb = np.empty((HEIGHT, WIDTH, 3), dtype=np.uint8)
        rgb[:] = ((8 * i + 40 * ep.seed) % 256, 128, 255 - (8 * i) % 256)
        state = np.array([np.sin(i / FPS), np.cos(i / FPS), ep.seed], dtype=np.float32)
        writer.add_frame({RGB_FEATURE: rgb, "observation.keypoints": to_flat(kp[i]), "observation.state": state})
    writer.meta.update({"source": f"synthetic:{ep.seed}", "intrinsics": INTRINSICS.to_json(),
                        "extrinsics": {"T_base_camera": np.eye(4).tolist()},
                        "original_image_size": [WIDTH, HEIGHT],
                        "frame_transform": {"kind": "identity", "source_size": [WIDTH, HEIGHT],
                                            "size": [WIDTH, HEIGHT], "crop_xywh": None}})
    return {"frames": ep.frames}


def write_synthetic(root: str | Path, episodes: list[SyntheticEpisode], workers: int = 1,
                    quiet: bool = True) -> Dataset:
    """Write (or resume) and pack a synthetic dataset; returns it."""
    ds = Dataset.create_or_open(root, synthetic_spec())
    jobs = [EpisodeJob(f"synthetic-{ep.seed:03d}", identity_key([str(ep.seed)], ep.__dict__, "synthetic"), ep)
            for ep in episodes]
    with ds.lock():
        run_jobs(ds, jobs, write_synthetic_episode, workers=workers, quiet=quiet, label="synthetic")
        ds.pack()
    return ds


def write_copies(root: str | Path, count: int, frames: int = 1) -> Dataset:
    """An unpacked dataset of ``count`` episodes ``ep-000000``, ``ep-000001``, ...: one real
    synthetic episode of ``frames`` frames written through the library, whose ``frames.parquet``
    and mp4 are hard-linked (copied where the filesystem has no links) under every key, with an
    ``episode.json`` of its own per key (the key, identity ``identity-<key>``). Cheap enough for
    10^5 episodes (benchmarks/pack_scale.py, the pack memory test); the caller packs it."""
    import json
    import os
    import shutil

    from .dataset.files import write_json

    ds = Dataset.create_or_open(root, synthetic_spec())
    with ds.writer("template", "identity-template") as w:
        write_synthetic_episode(w, SyntheticEpisode(frames, 0))
    template = ds.episode_dir("template")
    record = json.loads((template / "episode.json").read_text())
    sources = [p for p in sorted(template.iterdir()) if p.name != "episode.json"]
    keys = [f"ep-{i:06d}" for i in range(count)]
    for key in keys:
        dst = ds.episode_dir(key)
        dst.mkdir()
        for i, src in enumerate(sources):
            try:
                os.link(src, dst / src.name)
            except OSError:  # no links here, or the file has as many as it can (ext4: 65,000)
                shutil.copy2(src, dst / src.name)
                sources[i] = dst / src.name  # the next episodes link to the copy
        (dst / "episode.json").write_text(json.dumps(record | {"key": key, "identity": f"identity-{key}"}))
    shutil.rmtree(template)
    write_json(ds.work / "order.json", keys)
    return ds
