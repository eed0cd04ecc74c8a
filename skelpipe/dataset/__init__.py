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

from ..video import VideoSettings
from .pack import pack
from .reader import DatasetReader
from .schema import OVERLAY_FEATURE, RGB_FEATURE, DatasetSpec, Feature
from .work import Dataset, EpisodeWriter, stage_dataset

__all__ = ["Dataset", "DatasetReader", "DatasetSpec", "EpisodeWriter", "Feature", "VideoSettings",
           "RGB_FEATURE", "OVERLAY_FEATURE", "pack", "stage_dataset"]
