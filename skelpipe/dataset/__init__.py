"""The LeRobot v3.0 dataset every stage writes: schema, episode work area, pack, reader, validate.

A stage, in short::

    spec = DatasetSpec(kind="robot", fps=30, image_width=W, image_height=H, robot_type="fr3_xhand",
                       extra_features=(Feature.vector("observation.state", joint_names, unit="rad"),))
    jobs = [EpisodeJob(key, identity_key([file_sha256(bag)], cfg_json, "ingest-robot"), payload)]
    work = episode_work("ingest-robot", out, jobs, worker_fn, spec=spec)   # skelpipe.execution
    run = run_stage(work, cfg.executor, shard=cfg.shard, workers=cfg.workers)
    # any executor: skips done episodes, then registers the order and packs (atomic switch to
    # the new v3 layout); run.results hold each made episode's report

    def worker_fn(writer: EpisodeWriter, payload) -> dict:   # top-level, runs in a worker process
        writer.set_task("stack cups")
        for ...: writer.add_frame({RGB_FEATURE: rgb, KEYPOINTS_FEATURE: flat168, ...})
        writer.meta.update(source=..., intrinsics=intr.to_json(), ...)
        return report                                # commit happens after it returns

Later stages add a video to finished episodes: ``ds.add_video_feature(key)`` then
``ds.add_video(episode_key, key, frames, identity, width, height)`` per episode, then ``ds.pack()``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: name -> the module that defines it, imported on first use: ``skelpipe.dataset.schema`` (which a
#: config needs) must not pull in pyarrow and PyAV, or every ``--help`` would pay for them
_EXPORTS = {"Dataset": ".work", "EpisodeWriter": ".work", "stage_dataset": ".work", "DatasetReader": ".reader",
            "DatasetSpec": ".schema", "Feature": ".schema", "RGB_FEATURE": ".schema", "OVERLAY_FEATURE": ".schema",
            "VideoSettings": "..video_settings"}

if TYPE_CHECKING:
    from ..video_settings import VideoSettings
    from .reader import DatasetReader
    from .schema import OVERLAY_FEATURE, RGB_FEATURE, DatasetSpec, Feature
    from .work import Dataset, EpisodeWriter, stage_dataset


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
    globals()[name] = value
    return value


__all__ = ["Dataset", "DatasetReader", "DatasetSpec", "EpisodeWriter", "Feature", "VideoSettings",
           "RGB_FEATURE", "OVERLAY_FEATURE", "stage_dataset"]
