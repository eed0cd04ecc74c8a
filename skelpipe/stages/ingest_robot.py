"""``skelpipe ingest-robot``: robot recordings -> 2.5-D hand keypoints, actions and RGB video.

Each recording becomes one episode. All recordings are probed first (topics, joint names,
intrinsics, frame size), so a bad input fails before anything is written; if a recording still
fails mid-way (e.g. truncated), a dataset folder created by this run is removed again, and an
existing dataset keeps what it had. Finished episodes are skipped on a rerun (identity = bag
bytes + embodiment config + task + skelpipe version).
"""

from __future__ import annotations

import multiprocessing
import re
import shutil
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ..dataset import DatasetSpec, EpisodeWriter, Feature
from ..errors import BadConfig, BadInput
from ..execution import run_stage
from ..execution.work import EpisodeJob, episode_work
from ..hashing import file_sha256, identity_key
from ..progress import echo, warn
from ..robot.actions import action_names
from ..robot.convert import SOURCE_TIME_FEATURE, RecordingConverter, RecordingProbe, dataset_fps, probe_recording
from ..robot.embodiment import Embodiment, load_embodiment
from ..robot.rig import RigModel
from ..threads import gil_switch_interval
from ..video import VideoSettings
from .configs import IngestRobotConfig

STAGE = "ingest_robot"
#: GIL switch interval while a recording converts in the command's own process (s; Python's default
#: is 5 ms). There, with one worker, the encoder thread is the critical path and waits for the GIL
#: that the converter's pure-Python deserialisation holds: 0.5 ms cut the 60 s bag's wall time by
#: 5-10 %. Pool workers keep the default: beside a second worker the waits are hidden and the extra
#: switches cost CPU (docs/benchmarks.md).
GIL_SWITCH_INTERVAL_S = 0.0005


@dataclass
class IngestRobotResult:
    """dataset: the output folder. episodes: per-recording report (key, skipped, frames, sync)."""

    dataset: Path
    episodes: list[dict[str, Any]]


@dataclass(frozen=True)
class _Job:
    bag: str
    embodiment: str
    overrides: dict
    task: str
    chunk_frames: int
    sha256: str
    allow_damaged: bool = False
    probe: RecordingProbe | None = None    # the parent's probe: the worker does not probe again


def parse_overrides(items: tuple[str, ...]) -> dict[str, Any]:
    """``["a.b=1", "c=x"]`` -> ``{"a.b": 1, "c": "x"}`` (values parsed as YAML)."""
    import yaml

    out = {}
    for item in items:
        if "=" not in item:
            raise BadConfig(None, f"--set {item!r}: expected key=value")
        key, value = item.split("=", 1)
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise BadConfig(None, f"--set {item!r}: value is not valid YAML") from None
    return out


def dataset_spec(emb: Embodiment, fps: int, width: int, height: int, video: VideoSettings) -> DatasetSpec:
    """The robot dataset schema: keypoints + RGB (always) plus state and action vectors."""
    rig = RigModel(emb)
    return DatasetSpec(
        kind="robot", fps=int(fps), image_width=int(width), image_height=int(height),
        robot_type=emb.robot_type,
        extra_features=(Feature.vector("observation.state", emb.state_names(), unit="rad"),
                        Feature.vector("action", action_names(emb, rig.hand_joint_names),
                                       unit="m, 1 (6-D rotation), rad" if emb.actions.layout == "ee_pose" else "rad"),
                        Feature.vector(SOURCE_TIME_FEATURE, ["t"], dtype="int64", unit="ns")),
        video=video)


def _episode_keys(bags: tuple[Path, ...]) -> list[str]:
    keys, seen = [], {}
    for b in bags:
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(b).name.removesuffix(".mcap").removesuffix(".bag")).strip("._")
        stem = stem or "episode"
        n = seen.get(stem, 0)
        seen[stem] = n + 1
        keys.append(stem if n == 0 else f"{stem}-{n}")
    return keys


def ingest_worker(writer: EpisodeWriter, job: _Job) -> dict:
    """Convert one recording into one episode (top-level so process pools can pickle it)."""
    emb = load_embodiment(job.embodiment, job.overrides)
    writer.set_task(job.task)
    converter = RecordingConverter(emb, job.chunk_frames, job.allow_damaged)
    writer.expect_bursts(job.chunk_frames)  # the converter emits one synchronised chunk at a time
    writer.meta.update({"source": job.bag})
    in_pool_worker = multiprocessing.parent_process() is not None
    with gil_switch_interval(sys.getswitchinterval() if in_pool_worker else GIL_SWITCH_INTERVAL_S):
        result = converter.run(job.bag, writer.add_frame, probe=job.probe)
    writer.meta.update(result.meta)
    writer.meta["sha256"] = job.sha256
    if result.frames == 0:
        raise BadInput(job.bag, f"no usable frames ({result.report.summary()})")
    return {"frames": result.frames, "sync": result.report.to_json(), "summary": result.report.summary(),
            "timings_s": result.timings_s}


def run_ingest_robot(cfg: IngestRobotConfig) -> IngestRobotResult:
    """Ingest every recording of ``cfg.bags`` into the dataset ``cfg.out`` and pack it."""
    overrides = parse_overrides(cfg.overrides)
    emb = load_embodiment(cfg.embodiment, overrides)
    probes = [probe_recording(b, emb, skip_damaged=cfg.allow_damaged) for b in cfg.bags]  # fail early, before writing anything
    sizes = {p.plan.size for p in probes}
    if len(sizes) > 1:
        raise BadInput(cfg.bags[0], f"recordings store different frame sizes {sorted(sizes)}: set camera.resize")
    width, height = sizes.pop()
    fps = cfg.fps or dataset_fps(probes)
    spec = dataset_spec(emb, fps, width, height, cfg.video)

    urdfs = sorted({str(a.urdf) for a in emb.arms.values()} | {str(h.urdf) for h in emb.hands.values()})
    config_id = {"embodiment": emb.raw, "task": cfg.task, "urdf_sha256": [file_sha256(u) for u in urdfs]}
    jobs = []
    for key, bag, probe in zip(_episode_keys(cfg.bags), cfg.bags, probes):
        digest = file_sha256(bag)
        identity = identity_key([digest], config_id, STAGE)
        jobs.append(EpisodeJob(key, identity, _Job(str(Path(bag).resolve()), str(emb.path), overrides,
                                                    cfg.task, cfg.chunk_frames, digest, cfg.allow_damaged,
                                                    replace(probe, path=Path(bag).resolve()))))
    out = Path(cfg.out)
    work = episode_work("ingest-robot", out, jobs, ingest_worker, spec=spec)
    run = run_stage(work, cfg.executor, shard=cfg.shard, workers=cfg.workers, quiet=cfg.quiet)
    episodes = []
    for r in run.results:
        rep = dict(r.report)
        rep.update({"key": r.key, "skipped": r.skipped})
        episodes.append(rep)
        if r.report:
            echo(f"{r.key}: {rep.get('summary', '')}", cfg.quiet)
            for w in rep.get("sync", {}).get("warnings", []):
                warn(f"{r.key}: {w}")
    return IngestRobotResult(out, episodes)


def make_demo_bag(path: str | Path, duration_s: float = 3.0, seed: int = 0) -> Path:
    """Write a short bimanual FR3 + XHand (stand-in) ROS 2 MCAP for ``skelpipe demo``; returns the
    ``.mcap`` path. Use with ``embodiment="fr3_xhand"``; ``seed`` picks the joint trajectories."""
    from ..robot.synth import SynthSpec, write_synthetic_bag

    path = Path(path)
    if path.exists():
        shutil.rmtree(path)
    truth = write_synthetic_bag(path, SynthSpec(embodiment="fr3_xhand", fmt="ros2_mcap", duration_s=duration_s,
                                                width=480, height=360, seed=seed))
    return truth.path


__all__ = ["IngestRobotConfig", "IngestRobotResult", "run_ingest_robot", "make_demo_bag", "dataset_spec"]
