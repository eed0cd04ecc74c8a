"""Benchmark of training: clips/s the loader delivers against clips/s the model consumes.

- Data: a robot dataset (3 s demo MCAP -> ingest-robot -> render-overlay) and a human dataset
  (the bundled clip -> lift-human -> render-overlay) made by the stages in a temporary folder,
  or the datasets given with ``--robot`` / ``--human``.
- Encode: the one-off cache fill (overlay decode + resize + tiny VAE), clips/s.
- Loader: cotrain batches (2:1 robot:human) from the caches, in-process and with 2 loader
  processes (first batch excluded: process start-up), clips/s.
- Model: one training step (forward, backward, clip, AdamW) of the ``tiny`` and ``small``
  presets on CPU, clips/s consumed; on a CUDA machine also ``paper_real`` at full width with
  2 layers per expert in bf16. Without CUDA the GPU part is skipped and the output says so.
- Threads: the tiny step time (s) at 1 thread and at torch's default (all cores), which is how
  ``skelpipe train --threads`` got its default (``DEFAULT_THREADS``); every other row runs at
  ``--threads`` (default: that default) and the output records it.

Prints a table and replaces the ``train_step`` section of docs/benchmarks.md.
Usage: ``python benchmarks/train_step.py [--steps 10] [--threads N] [--robot D] [--human D] [--no-write]``
"""

from __future__ import annotations

import argparse
import datetime as dt
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

from common import write_section
from skelpipe.dataset import DatasetReader
from skelpipe.dataset.stats import ActionNorm
from skelwam_model import SkelWAM, SkelWAMConfig, TrainMode
from skelwam_model.data.cache import DatasetCache, EncoderSpec, build_text_encoder, build_vae
from skelwam_model.data.clips import (
    BatchSource,
    ClipSampler,
    DatasetSource,
    Domain,
    batches,
    clip_refs,
    invalid_keypoints,
    load_episodes,
)
from skelwam_model.modeling.config import DEFAULT_THREADS
from skelwam_model.presets import load_preset
from skelwam_model.training.train import keypoint_stats_over

ROOT = Path(__file__).resolve().parents[1]


def make_datasets(root: Path) -> tuple[Path, Path]:
    from skelpipe.stages.ingest_robot import IngestRobotConfig, make_demo_bag
    from skelpipe.stages.ingest_robot import run_ingest_robot as ingest
    from skelpipe.stages.lift_human import lift_demo
    from skelpipe.stages.render_overlay import RenderOverlayConfig
    from skelpipe.stages.render_overlay import run_render_overlay as render

    bag = make_demo_bag(root / "bag", duration_s=3.0)
    ingest(IngestRobotConfig(bags=(bag,), embodiment="fr3_xhand", out=root / "robot", task="stack cups", quiet=True))
    lift_demo(root / "human", quiet=True)
    for name in ("robot", "human"):
        render(RenderOverlayConfig(root / name, quiet=True))
    return root / "robot", root / "human"


def encode(roots: list[Path], cfg: SkelWAMConfig, cache_root: Path) -> tuple[dict[Path, DatasetCache], float]:
    """Fill fresh caches; returns them and the clips/s of the fill."""
    spec = EncoderSpec()
    vae, vae_id = build_vae(spec, cfg.video.latent_channels)
    text, text_id = build_text_encoder(spec, cfg.video.text_dim, cfg.video.text_len)
    caches, clips = {}, 0
    start = time.perf_counter()
    for i, root in enumerate(roots):
        caches[root] = DatasetCache(root, cfg.clip, vae_id, text_id, cache_dir=cache_root / str(i))
        caches[root].encode(vae, text)
        clips += sum(int(e["length"]) for e in DatasetReader(root).episodes)
    return caches, clips / (time.perf_counter() - start)


def loader_rate(robot: Path, human: Path, caches, cfg: SkelWAMConfig, batch: int, steps: int,
                workers: int) -> float:
    stats = keypoint_stats_over([robot, human])
    norm = ActionNorm.from_datasets([robot])
    sources = {Domain.ROBOT: [DatasetSource(load_episodes(robot, stats, norm), caches[robot])],
               Domain.HUMAN: [DatasetSource(load_episodes(human, stats, None), caches[human])]}
    sampler = ClipSampler(clip_refs(Domain.ROBOT, [sources[Domain.ROBOT][0].episodes]),
                          clip_refs(Domain.HUMAN, [sources[Domain.HUMAN][0].episodes]), (2, 1))
    source = BatchSource(sampler, sources, cfg.clip, invalid_keypoints(stats), batch, with_actions=False,
                         action_dim=len(norm.names))
    warm = 1 + 8 * workers                              # start-up and worker spawn excluded
    it = batches(source, 0, steps + warm, workers)
    for _ in range(warm):
        next(it)
    start = time.perf_counter()
    n = sum(1 for _ in it)
    return n * batch / (time.perf_counter() - start)


def model_rate(cfg: SkelWAMConfig, batch: int, steps: int, device="cpu", dtype=torch.float32) -> float:
    """Clips/s consumed by full JOINT training steps on random data of the right shapes."""
    torch.manual_seed(0)
    model = SkelWAM(cfg).to(device)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4, betas=(0.9, 0.95))
    kp = lambda n: torch.cat([torch.randn(batch, n, 2, 21, 3, device=device),
                              torch.full((batch, n, 2, 21, 1), 0.5, device=device)], -1)
    data = {"video_latents": torch.randn(batch, *cfg.latent_shape, device=device),
            "keypoints": kp(cfg.clip.num_frames), "keypoint_history": kp(cfg.clip.history),
            "text": torch.randn(batch, cfg.video.text_len, cfg.video.text_dim, device=device),
            "actions": torch.randn(batch, cfg.clip.action_len, cfg.action.action_dim, device=device)}
    times = []
    for i in range(steps + 2):
        if device != "cpu":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        with torch.autocast("cuda", dtype=dtype, enabled=device != "cpu"):
            loss = model.losses(data, TrainMode.JOINT).total
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)
        if device != "cpu":
            torch.cuda.synchronize()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    return batch / statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--threads", type=int, default=DEFAULT_THREADS)
    ap.add_argument("--robot", type=Path)
    ap.add_argument("--human", type=Path)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    tiny = load_preset("tiny")
    all_cores = torch.get_num_threads()                 # torch's default: one per core
    sweep = []
    for n in sorted({1, all_cores}):
        torch.set_num_threads(n)
        sweep.append((f"{n}" + (" (torch default)" if n == all_cores else ""),
                      args.batch / model_rate(tiny, args.batch, args.steps)))
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        robot, human = (args.robot, args.human) if args.robot and args.human else make_datasets(tmp)
        caches, encode_cps = encode([robot, human], tiny, tmp / "cache")
        rows = [("encode (decode 384 px overlay, resize, tiny VAE)", "cache fill", encode_cps)]
        rows.append(("loader, in-process", f"cotrain 2:1, batch {args.batch}",
                     loader_rate(robot, human, caches, tiny, args.batch, 5 * args.steps, 0)))
        rows.append(("loader, 2 worker processes", f"cotrain 2:1, batch {args.batch}",
                     loader_rate(robot, human, caches, tiny, args.batch, 20 * args.steps, 2)))
    rows.append(("model step, tiny (CPU)", f"JOINT, batch {args.batch}", model_rate(tiny, args.batch, args.steps)))
    rows.append(("model step, small (CPU)", f"JOINT, batch {args.batch}",
                 model_rate(load_preset("small"), args.batch, max(3, args.steps // 2))))
    gpu = "GPU: skipped (no CUDA device here; no GPU machine was lent to this task)."
    if torch.cuda.is_available():
        base = load_preset("paper_real")
        cfg = base.with_(video=replace(base.video, num_layers=2))
        rate = model_rate(cfg, 1, 3, "cuda", torch.bfloat16)
        rows.append((f"model step, paper_real 2 layers ({torch.cuda.get_device_name()})", "JOINT bf16, batch 1", rate))
        gpu = "GPU: paper_real at full width, 2 layers per expert, bf16 autocast, fp32 AdamW."
    from common import table
    md = "\n".join([
        "### Training (`benchmarks/train_step.py`)", "",
        f"Run {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC; torch {torch.__version__}; "
        f"{torch.get_num_threads()} torch threads (`skelpipe train --threads` default: {DEFAULT_THREADS}; "
        "shared machine: CPU numbers are indicative).", "",
        "Datasets made by the stages (3 s robot MCAP, 202-frame human clip, 384 px overlays). The loader "
        "reads only the caches; a step consumes one batch.", "",
        table(["what", "setting", "clips/s"], rows), "",
        f"The in-process loader delivers {rows[1][2] / rows[3][2]:.0f}x the clips the tiny model consumes "
        f"({rows[1][2] / rows[4][2]:.0f}x for small), so training is compute-bound and `--loader-workers 0` "
        "(the default) is right on CPU; worker processes add per-batch IPC that only pays off when "
        "reading large cached latents (paper presets) from disk.", "",
        f"Tiny training step (JOINT, batch {args.batch}) against torch threads on this {all_cores}-core machine:", "",
        table(["torch threads", "s / step"], sweep), "", gpu])
    print(md)
    if not args.no_write:
        write_section("train_step", md)


if __name__ == "__main__":
    main()
