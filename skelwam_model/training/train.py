"""Train Skel-WAM on skelpipe datasets: robot-only ``joint`` or human-robot ``cotrain``.

- joint: one stage, ``L_V + 2 L_K + 2 L_a`` over all experts, robot clips only.
- cotrain: stage ``mot`` trains the MoT on robot and human clips mixed at ``ratio`` with
  ``L_V + 2 L_K``; stage ``action`` copies P_v from the trained MoT into the Action Expert,
  freezes the MoT and trains the Action Expert on robot clips with ``L_a``.
- action: stage ``action`` alone, on the MoT of ``--init RUN_DIR`` (or ``wan2.2=DIR``).

``condition`` (the paper's ablations, :class:`skelwam_model.modeling.config.Condition`) picks the video
that is encoded and predicted and whether keypoint streams exist; ``init`` where weights start
(:mod:`.init`); ``stats`` / ``action_stats`` fix the normalisation; ``threads`` the torch
intra-op threads, set before any torch work.

Each stage: AdamW (0.9, 0.95), cosine schedule with linear warm-up, gradient clipping, bf16
autocast on CUDA. Steps are numbered globally across stages (1-based in the logs). Every step's
flow noise comes from a generator seeded by (seed, step, rank) and every batch is a pure
function of the step, so resuming from a checkpoint reproduces the uninterrupted run exactly.

Run folder (files: :mod:`.checkpoints`, :mod:`.metrics`; processes: :mod:`.distributed`)::

    run.json                 config (condition, init, ...), model config, datasets, encoder
                             identities, stats and their sha256, init source and its sha256
    keypoint_stats.json      shared u, v, d normalisation (all training datasets)
    action_stats.json        per-dimension action normalisation (names, units)
    vae.safetensors          the built-in VAE's weights (tiny VAE only; predict decodes with it)
    metrics.jsonl            one line per step ("train") and per evaluation ("eval")
    loss_curves.png
    checkpoints/step_0000025/{model,optimizer}.safetensors, state.json ; checkpoints/latest
    model.safetensors        final weights
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import shutil
import time
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file
from torch import nn

from skelpipe.dataset.files import atomic_write_text as atomic_text
from skelpipe.dataset.reader import DatasetReader
from skelpipe.dataset.stats import ActionNorm, KeypointStats, keypoint_stats_of
from skelpipe.errors import BadConfig, BadDataset, BadInput
from skelpipe.hashing import canonical_json
from skelpipe.progress import echo, progress_bar

from ..data.cache import (
    DatasetCache,
    EncodeReport,
    build_text_encoder,
    build_vae,
    cache_dir_for,
    encode_datasets,
)
from ..data.clips import (
    BatchSource,
    ClipSampler,
    DatasetSource,
    Domain,
    batches,
    clip_refs,
    invalid_keypoints,
    load_episodes,
)
from ..data.timebase import needs_resampling, resampling_note
from ..modeling.config import Condition, SkelWAMConfig
from ..modeling.flow import LossWeighting
from ..modeling.model import SkelWAM, TrainMode
from ..presets import load_preset
from ..weights.checkpoints import (
    latest_checkpoint,
    load_optimizer,
    load_weights,
    model_config_from_json,
    read_checkpoint_state,
    write_checkpoint,
)
from .config import Parallel, TrainConfig, TrainingMode, to_json
from .distributed import Dist, all_mean, barrier, init_distributed
from .init import InitSource, apply_init, check_init
from .metrics import log_row, plot_losses, read_metrics, truncate_metrics

# ---- stages, schedule ---------------------------------------------------------------------

@dataclass(frozen=True)
class Stage:
    name: str
    mode: TrainMode
    steps: int
    first: int  # global index of its first step (0-based)


def plan_stages(cfg: TrainConfig) -> list[Stage]:
    if cfg.mode is TrainingMode.JOINT:
        return [Stage("joint", TrainMode.JOINT, cfg.steps, 0)]
    if cfg.mode is TrainingMode.ACTION:
        return [Stage("action", TrainMode.ACTION, cfg.steps, 0)]
    return [Stage("mot", TrainMode.MOT, cfg.steps, 0),
            Stage("action", TrainMode.ACTION, cfg.action_steps or cfg.steps, cfg.steps)]


def lr_factor(step: int, total: int, warmup: float) -> float:
    """Linear warm-up over ``warmup * total`` steps, then cosine decay to 0 at ``total``."""
    warm = max(1, int(round(warmup * total))) if warmup > 0 else 0
    if step < warm:
        return (step + 1) / warm
    progress = (step - warm) / max(1, total - warm)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def step_generator(seed: int, step: int, rank: int, device) -> torch.Generator:
    """The flow-noise generator of one global step on one rank (seeded, order-free)."""
    g = torch.Generator(device=device)
    g.manual_seed(int(np.random.SeedSequence([seed, step, rank]).generate_state(1, np.uint64)[0] >> 1))
    return g


# ---- distributed --------------------------------------------------------------------------


class Objective(nn.Module):
    """The module DDP / FSDP wrap: forward = the losses of one batch (total, video, kp, action)."""

    def __init__(self, model: SkelWAM):
        super().__init__()
        self.model = model

    def forward(self, batch: dict[str, torch.Tensor], mode: TrainMode, generator: torch.Generator):
        t = self.model.losses(batch, mode, generator)
        return t.total, t.video, t.keypoint, t.action


# ---- preparing a run ------------------------------------------------------------------------

def uses_fsdp(cfg: TrainConfig, d: Dist) -> bool:
    return d.world > 1 and (cfg.parallel is Parallel.FSDP or
                            (cfg.parallel is Parallel.AUTO and cfg.preset.startswith("paper")))


def wrap(objective: Objective, d: Dist, cfg: TrainConfig) -> nn.Module:
    """Plain module (one process), FSDP2 at the root (shards parameters, gradients and AdamW
    state; applied once, stages then only toggle requires_grad) or DDP (re-wrapped per stage)."""
    if d.world == 1:
        return objective
    if uses_fsdp(cfg, d):
        from torch.distributed.fsdp import fully_shard
        return fully_shard(objective)
    from torch.nn.parallel import DistributedDataParallel
    return DistributedDataParallel(objective, device_ids=[d.device.index] if d.device.type == "cuda" else None)


def dataset_kind(root: Path) -> str:
    reader = DatasetReader(root)
    kind = reader.skelpipe.get("kind")
    if kind is None:
        kind = "robot" if "action" in reader.info["features"] else "human"
    return kind


def check_datasets(cfg: TrainConfig) -> None:
    for root, want in [(r, "robot") for r in cfg.robot] + [(h, "human") for h in cfg.human]:
        if not Path(root).is_dir():
            raise BadDataset(root, "dataset folder not found")
        kind = dataset_kind(Path(root))
        if want == "robot" and kind != "robot":
            raise BadInput(root, f"is a {kind} dataset; give it with --human (robot datasets need actions)")
        if want == "human" and kind != "human":
            raise BadInput(root, f"is a {kind} dataset; give it with --robot")
        reader = DatasetReader(root)
        if want == "robot" and "action" not in reader.info["features"]:
            raise BadInput(root, "robot dataset has no 'action' feature")
        video = cfg.condition.video_feature
        if video not in reader.video_keys:
            hint = f"; run `skelpipe render-overlay {root}` first" if "overlay" in video else ""
            raise BadInput(root, f"has no video {video!r} (condition {cfg.condition.value}){hint}")


def keypoint_stats_over(roots: list[Path]) -> KeypointStats:
    """Shared (u, v, d) statistics over every training dataset, human and robot together."""
    return KeypointStats.combine([keypoint_stats_of(Path(r)) for r in roots])


def build_model_config(preset: str, action_dim: int, condition: Condition = Condition.SKELETON,
                       flow_weighting: LossWeighting | None = None) -> SkelWAMConfig:
    """The preset with the datasets' action dimension, the condition and (if given) the loss
    weighting of the keypoint and action flows."""
    base = load_preset(preset)
    flow = base.flow if flow_weighting is None else dataclasses.replace(
        base.flow, weighting_keypoint=flow_weighting, weighting_action=flow_weighting)
    return base.with_(action=dataclasses.replace(base.action, action_dim=action_dim), condition=condition, flow=flow)


def stats_sha256(obj: dict) -> str:
    """sha256 of a statistics JSON object (canonical form): equal statistics, equal hash."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()


def run_keypoint_stats(cfg: TrainConfig, init: InitSource | None) -> tuple[KeypointStats, str]:
    """The run's keypoint statistics and where they came from: ``--stats``, else the ``--init``
    run's, else computed over every training dataset (said on stderr)."""
    if cfg.stats is not None:
        try:
            return KeypointStats.load(cfg.stats), str(cfg.stats.resolve())
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise BadInput(cfg.stats, f"stats: not a `skelpipe stats` JSON ({exc})") from None
    if init is not None and init.kind == "run":
        echo(f"keypoint statistics: those of the --init run {init.path} (pass --stats FILE to choose)", cfg.quiet)
        return KeypointStats.from_json(init.run_info()["keypoint_stats"]), str(init.path.resolve())
    roots = list(cfg.robot + cfg.human)
    echo(f"keypoint statistics computed over {len(roots)} dataset(s) ({', '.join(str(r) for r in roots)}); "
         "pass --stats FILE (`skelpipe stats`) to share them between runs", cfg.quiet)
    return keypoint_stats_over(roots), "computed"


def run_action_norm(cfg: TrainConfig) -> tuple[ActionNorm, str]:
    """The run's action statistics: ``--action-stats``, else computed over the robot datasets."""
    if cfg.action_stats is None:
        echo(f"action statistics computed over {len(cfg.robot)} robot dataset(s); pass --action-stats FILE "
             "(skelpipe stats --action-out, or a run's action_stats.json) to share them between runs", cfg.quiet)
        return ActionNorm.from_datasets(list(cfg.robot)), "computed"
    try:
        norm = ActionNorm.from_json(json.loads(cfg.action_stats.read_text()))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise BadInput(cfg.action_stats, f"action_stats: not an action_stats.json ({exc})") from None
    if not len(norm.names) == len(norm.mean) == len(norm.std):
        raise BadInput(cfg.action_stats, "action_stats: names, mean and std differ in length")
    for root in cfg.robot:
        feat = DatasetReader(root).info["features"]["action"]
        names = tuple(feat.get("names") or [str(i) for i in range(feat["shape"][0])])
        if names != norm.names:
            raise BadInput(root, f"its action names differ from those of --action-stats {cfg.action_stats}")
    return norm, str(cfg.action_stats.resolve())


def open_caches(cfg: TrainConfig, model_cfg: SkelWAMConfig, ids: tuple[str, str]) -> dict[Path, DatasetCache]:
    """A cache per dataset (same VAE / text encoder / clip geometry for all)."""
    return {root: DatasetCache(root, model_cfg.clip, ids[0], ids[1], cfg.anchor_stride, cfg.encoders.latent_dtype,
                               cache_dir_for(root, cfg.cache_dir), cfg.condition.video_feature)
            for root in cfg.robot + cfg.human}


def ensure_encoded(cfg: TrainConfig, caches: dict[Path, DatasetCache], model_cfg: SkelWAMConfig,
                   device: torch.device) -> list[EncodeReport]:
    """Encode what the caches lack (the only place training touches the VAE / text encoder)."""
    todo = {root: c.missing() for root, c in caches.items()}
    roots = [root for root, (eps, prompts) in todo.items() if eps or prompts]
    if not roots:
        return []
    v = model_cfg.video
    with progress_bar(cfg.quiet) as bar:
        task = bar.add_task("encode", total=sum(len(todo[r][0]) for r in roots))
        return encode_datasets(roots, model_cfg.clip, v.latent_channels, v.text_dim, v.text_len, cfg.encoders,
                               cfg.anchor_stride, cfg.cache_dir, device, progress=lambda: bar.advance(task),
                               video_key=cfg.condition.video_feature)


# ---- checkpoints ----------------------------------------------------------------------------


# ---- metrics and plots ----------------------------------------------------------------------


# ---- the loop -------------------------------------------------------------------------------

@dataclass(frozen=True)
class TrainResult:
    run: Path
    steps_done: int
    total_steps: int
    final_loss: dict[str, float]
    eval_first: dict[str, float]
    eval_last: dict[str, float]
    checkpoint: Path | None


def _stage_sources(cfg: TrainConfig, stage: Stage, sources: dict[Domain, list[DatasetSource]], model_cfg,
                   kp_stats: KeypointStats, d: Dist, stage_index: int) -> BatchSource:
    robot = clip_refs(Domain.ROBOT, [s.episodes for s in sources[Domain.ROBOT]], cfg.anchor_stride)
    human = clip_refs(Domain.HUMAN, [s.episodes for s in sources.get(Domain.HUMAN, [])], cfg.anchor_stride)
    ratio = cfg.ratio if stage.mode is TrainMode.MOT else (1, 0)
    try:
        sampler = ClipSampler(robot, human if ratio[1] else (), ratio, seed=cfg.seed * 1000 + stage_index)
    except ValueError as exc:
        raise BadInput(cfg.robot[0], str(exc)) from None
    return BatchSource(sampler, sources, model_cfg.clip, invalid_keypoints(kp_stats), cfg.batch_size,
                       with_actions=stage.mode is not TrainMode.MOT, action_dim=model_cfg.action.action_dim,
                       rank=d.rank, world=d.world)


def _to(batch: dict[str, torch.Tensor], device) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def _prepare_stage(model: SkelWAM, stage: Stage, cfg: TrainConfig, d: Dist, sharded: nn.Module | None):
    """Freeze what the stage does not train; returns (wrapped module, optimizer, scheduler)."""
    if stage.mode is not TrainMode.MOT:   # joint steps copy it again after every update
        model.action_expert.copy_video_projection(model.mot.video.patch_embedding)
    model.mot.requires_grad_(stage.mode is not TrainMode.ACTION)
    model.action_expert.requires_grad_(stage.mode is not TrainMode.MOT)
    model.action_expert.video_patch_embedding.requires_grad_(False)
    module = sharded if sharded is not None else wrap(Objective(model), d, cfg)
    params = [p for p in module.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(params, lr=cfg.lr, betas=(0.9, 0.95), weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: lr_factor(s, stage.steps, cfg.warmup))
    return module, optimizer, scheduler


@torch.no_grad()
def _evaluate(module: nn.Module, batch, mode: TrainMode, cfg: TrainConfig, d: Dist) -> dict[str, float]:
    """Losses on a fixed batch with fixed noise: a smooth measure of progress."""
    gen = step_generator(cfg.seed, 2 ** 40, d.rank, d.device)  # not a training step
    batch = {k: v for k, v in batch.items() if k != "domain"}
    with _autocast(d):
        terms = module(_to(batch, d.device), mode, gen)
    vals = all_mean([float(t.detach()) for t in terms], d)
    return dict(zip(("loss", "video", "keypoint", "action"), vals))


def _autocast(d: Dist):
    if d.device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return nullcontext()


def prepare_run(cfg: TrainConfig, d: Dist) -> dict:
    """Check inputs, compute the shared statistics, fill the caches and write run.json (rank 0),
    or, on --resume, check that the stored run matches the config."""
    run = Path(cfg.out)
    info_path = run / "run.json"
    if d.main:
        if cfg.resume and not info_path.is_file():
            raise BadConfig(run, "resume: nothing to resume (no run.json in this folder); drop --resume to start a run")
        check_datasets(cfg)
        if info_path.is_file() and not cfg.resume:
            raise BadConfig(run, "out: this run folder already holds a run; pass --resume to continue it "
                                 "or choose another --out")
        if cfg.resume and info_path.is_file():
            info = json.loads(info_path.read_text())
            if info["config"] != cfg.identity_json():
                diff = sorted(k for k in cfg.identity_json() if info["config"].get(k) != cfg.identity_json()[k])
                raise BadConfig(info_path, f"resume: the run was started with other options ({', '.join(diff)})")
        else:
            if run.exists() and not run.is_dir():
                raise BadConfig(run, "out: exists and is not a folder")
            init = InitSource.parse(cfg.init) if cfg.init else None
            action_norm, action_source = run_action_norm(cfg)
            kp_stats, kp_source = run_keypoint_stats(cfg, init)
            model_cfg = build_model_config(cfg.preset, len(action_norm.names), cfg.condition, cfg.flow_weighting)
            init_info = check_init(init, model_cfg) if init is not None else None
            vae, vae_id = build_vae(cfg.encoders, model_cfg.video.latent_channels)
            _, text_id = build_text_encoder(cfg.encoders, model_cfg.video.text_dim, model_cfg.video.text_len)
            run.mkdir(parents=True, exist_ok=True)
            if cfg.encoders.vae == "tiny":
                save_file(vae.state_dict(), str(run / "vae.safetensors"))
            kp_stats.save(run / "keypoint_stats.json")
            (run / "action_stats.json").write_text(json.dumps(action_norm.to_json(), indent=2) + "\n")
            info = {"format": "skelwam-run", "version": 1, "config": cfg.identity_json(),
                    "model": to_json(model_cfg), "encoders": {"vae": vae_id, "text": text_id},
                    "keypoint_stats": kp_stats.to_json(), "action": action_norm.to_json(),
                    "stats": {"keypoint": {"source": kp_source, "sha256": stats_sha256(kp_stats.to_json())},
                              "action": {"source": action_source, "sha256": stats_sha256(action_norm.to_json())}},
                    "init": init_info,
                    "datasets": {"robot": [_describe(r) for r in cfg.robot],
                                 "human": [_describe(h) for h in cfg.human]},
                    "control_hz": model_cfg.clip.control_hz}
            atomic_text(info_path, json.dumps(info, indent=2) + "\n")
    barrier(d)
    return json.loads(info_path.read_text())


def _describe(root: Path) -> dict:
    r = DatasetReader(root)
    return {"path": str(Path(root).resolve()), "episodes": r.num_episodes, "fps": r.fps,
            "robot_type": r.info.get("robot_type")}


def train(cfg: TrainConfig) -> TrainResult:
    """Run (or resume) training; see the module docstring."""
    torch.set_num_threads(cfg.threads)           # before any torch work (docs/benchmarks.md)
    d = init_distributed()
    torch.manual_seed(cfg.seed)
    info = prepare_run(cfg, d)
    run = Path(cfg.out)
    model_cfg = model_config_from_json(info["model"])
    kp_stats = KeypointStats.from_json(info["keypoint_stats"])
    action_norm = ActionNorm.from_json(info["action"])
    caches = open_caches(cfg, model_cfg, (info["encoders"]["vae"], info["encoders"]["text"]))
    if d.main:
        ensure_encoded(cfg, caches, model_cfg, d.device)
    barrier(d)
    hz = model_cfg.clip.control_hz
    for root in cfg.robot + cfg.human:
        fps = DatasetReader(root).fps
        if d.main and needs_resampling(fps, hz):
            echo(resampling_note(str(root), fps, hz), cfg.quiet)
    sources = {Domain.ROBOT: [DatasetSource(load_episodes(r, kp_stats, action_norm, hz), caches[r]) for r in cfg.robot],
               Domain.HUMAN: [DatasetSource(load_episodes(h, kp_stats, None, hz), caches[h]) for h in cfg.human]}

    torch.manual_seed(cfg.seed)
    model = SkelWAM(model_cfg).to(d.device)
    if cfg.init:
        summary = apply_init(model, InitSource.parse(cfg.init))
        if d.main:
            echo(f"init {cfg.init}: {summary}", cfg.quiet)
    model.mot.gradient_checkpointing = cfg.gradient_checkpointing
    stages = plan_stages(cfg)
    total = sum(s.steps for s in stages)
    stop = min(total, cfg.stop_after) if cfg.stop_after is not None else total

    start, ckpt_state, ckpt = 0, None, latest_checkpoint(run) if cfg.resume else None
    if cfg.resume and ckpt is None and (run / "checkpoints").exists():
        raise BadInput(run, "resume: no complete checkpoint to resume from")
    if ckpt is not None:
        ckpt_state = read_checkpoint_state(ckpt)
        start = int(ckpt_state["step"])
        model.load_state_dict(load_weights(ckpt / "model.safetensors"))  # before any wrapping
    if d.main:
        truncate_metrics(run, start)

    sharded = wrap(Objective(model), d, cfg) if uses_fsdp(cfg, d) else None
    metrics_fh = open(run / "metrics.jsonl", "a") if d.main else None
    last_terms: dict[str, float] = {}
    eval_first = eval_last = {}
    written: Path | None = None
    try:
        with progress_bar(cfg.quiet or not d.main) as bar:
            task = bar.add_task("train", total=total, completed=start)
            for index, stage in enumerate(stages):
                end = stage.first + stage.steps
                if end <= start or stage.first >= stop:
                    continue
                module, optimizer, scheduler = _prepare_stage(model, stage, cfg, d, sharded)
                if ckpt is not None and ckpt_state["stage"] == stage.name:
                    _restore_optimizer(module, optimizer, scheduler, ckpt, ckpt_state)
                ckpt = None  # a checkpoint at the end of an earlier stage needs its weights only
                source = _stage_sources(cfg, stage, sources, model_cfg, kp_stats, d, index)
                eval_batch = source[2 ** 40]   # a fixed batch, far beyond the steps drawn
                local0 = max(start, stage.first) - stage.first
                if local0 == 0:
                    ev = _evaluate(module, eval_batch, stage.mode, cfg, d)
                    log_row(metrics_fh, {"kind": "eval", "step": stage.first, "stage": stage.name, **ev})
                    eval_first = eval_first or ev
                module.train()
                stage_stop = min(stage.steps, stop - stage.first)
                for local, batch in zip(range(local0, stage_stop),
                                        batches(source, local0, stage_stop, cfg.workers)):
                    g = stage.first + local
                    t0 = time.perf_counter()
                    domain = batch.pop("domain")
                    with _autocast(d):
                        terms = module(_to(batch, d.device), stage.mode, step_generator(cfg.seed, g, d.rank, d.device))
                    terms[0].backward()
                    params = [p for p in module.parameters() if p.requires_grad]
                    grad_norm = float(torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip))
                    lr = optimizer.param_groups[0]["lr"]
                    optimizer.step()
                    scheduler.step()
                    optimizer.zero_grad(set_to_none=True)
                    if stage.mode is TrainMode.JOINT:          # the Action Expert's frozen P_v follows the MoT's
                        model.action_expert.copy_video_projection(model.mot.video.patch_embedding)
                    vals = all_mean([float(t.detach()) for t in terms], d)
                    counts = all_mean([float((domain == 0).sum()), float((domain == 1).sum())], d)
                    last_terms = dict(zip(("loss", "video", "keypoint", "action"), vals))
                    log_row(metrics_fh, {"kind": "train", "step": g + 1, "stage": stage.name, "lr": lr, **last_terms,
                                      "grad_norm": grad_norm, "robot_clips": round(counts[0] * d.world),
                                      "human_clips": round(counts[1] * d.world),
                                      "stage_start": local == 0 and index > 0,
                                      "wall_s": round(time.perf_counter() - t0, 5)})
                    bar.update(task, advance=1, description=f"{stage.name} loss {vals[0]:.4f}")
                    done = g + 1
                    if done % cfg.checkpoint_every == 0 or done == stop or local + 1 == stage.steps:
                        ev = _evaluate(module, eval_batch, stage.mode, cfg, d)
                        log_row(metrics_fh, {"kind": "eval", "step": done, "stage": stage.name, **ev})
                        eval_last = ev
                        state = {"step": done, "stage": stage.name, "stage_step": local + 1,
                                 "scheduler": scheduler.state_dict(),
                                 "sampler": {"seed": source.sampler.seed, "ratio": list(source.sampler.ratio),
                                             "draws": (local + 1) * cfg.batch_size * d.world},
                                 "eval": ev, "world_size": d.world}
                        written = write_checkpoint(run, done, module, optimizer, state, d) or written
                        if d.main:
                            metrics_fh.flush()
                            plot_losses(run)
        if d.main and stop == total:
            final = latest_checkpoint(run)
            if final is not None and read_checkpoint_state(final)["step"] == total:
                shutil.copyfile(final / "model.safetensors", run / "model.safetensors")
    finally:
        if metrics_fh is not None:
            metrics_fh.close()
    if d.main and (run / "metrics.jsonl").is_file():
        plot_losses(run)
    rows = read_metrics(run) if d.main else []
    evals = [r for r in rows if r["kind"] == "eval"]
    strip = lambda r: {k: r[k] for k in ("loss", "video", "keypoint", "action")}
    return TrainResult(run, stop, total, last_terms, strip(evals[0]) if evals else eval_first,
                       strip(evals[-1]) if evals else eval_last, written or latest_checkpoint(run))


def _restore_optimizer(module, optimizer, scheduler, ckpt: Path, state: dict) -> None:
    from torch.distributed.checkpoint.state_dict import StateDictOptions, set_optimizer_state_dict
    set_optimizer_state_dict(module, optimizer, load_optimizer(ckpt / "optimizer.safetensors"),
                             options=StateDictOptions(full_state_dict=True))
    scheduler.load_state_dict(state["scheduler"])


