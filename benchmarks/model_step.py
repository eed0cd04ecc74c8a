"""Benchmark of the Skel-WAM model: CPU train steps, paper-scale sizes on the meta device, GPU smoke.

- CPU: one JOINT training step (forward of all three losses, backward, AdamW) and one V -> K -> A
  sample for the ``tiny`` and ``small`` presets; step time and MoT tokens per second.
- Meta device: parameter counts and saved-for-backward activation bytes (bf16, batch 1, no
  gradient checkpointing) of ``paper_real`` and ``paper_sim``, without allocating memory.
- GPU (only where CUDA is present): one bf16 forward + backward of ``paper_real`` at full width
  with 2 layers per expert; time and peak memory. Skipped otherwise, and the output says so.

Prints a table and replaces the ``model_step`` section of docs/benchmarks.md.
Usage: ``python benchmarks/model_step.py [--steps 5] [--threads 2] [--no-write]``
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import time
from dataclasses import replace
from pathlib import Path

import torch

from common import DOC, write_section
from skelwam_model import Observation, SkelWAM, SkelWAMConfig, TrainMode, sample
from skelwam_model.modeling.blocks import param_count
from skelwam_model.presets import load_preset

ROOT = Path(__file__).resolve().parents[1]


GIB = 2 ** 30


def random_batch(cfg: SkelWAMConfig, batch: int, dtype=torch.float32, device="cpu") -> dict:
    """A batch of the right shapes (values are noise; keypoint m channel = +-0.5)."""
    def kp(frames):
        x = torch.randn(batch, frames, *cfg.keypoint_shape, dtype=dtype, device=device)
        x[..., 3] = 0.5
        return x

    return {"video_latents": torch.randn(batch, *cfg.latent_shape, dtype=dtype, device=device),
            "keypoints": kp(cfg.clip.num_frames), "keypoint_history": kp(cfg.clip.history),
            "text": torch.randn(batch, cfg.video.text_len, cfg.video.text_dim, dtype=dtype, device=device),
            "actions": torch.randn(batch, cfg.clip.action_len, cfg.action.action_dim, dtype=dtype,
                                   device=device)}


def cpu_step(name: str, steps: int, batch: int = 2) -> dict:
    """Median train-step and sampling time of a preset on CPU."""
    cfg = load_preset(name)
    torch.manual_seed(0)
    model = SkelWAM(cfg)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4,
                            betas=(0.9, 0.95), weight_decay=1e-2)
    data = random_batch(cfg, batch)
    times = []
    for i in range(steps + 2):                       # two warm-up steps
        start = time.perf_counter()
        losses = model.losses(data, TrainMode.JOINT)
        opt.zero_grad(set_to_none=True)
        losses.total.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - start)
    step = statistics.median(times)
    obs = Observation(data["video_latents"][:, :, :1], data["keypoints"][:, 0], data["keypoint_history"],
                      data["text"])
    sample(model.eval(), obs)                        # warm-up
    start = time.perf_counter()
    sample(model, obs)
    sample_s = time.perf_counter() - start
    return {"preset": name, "batch": batch, "S": cfg.seq_len, "mot_params": param_count(model.mot),
            "ae_params": param_count(model.action_expert), "step_s": step,
            "tokens_per_s": batch * cfg.seq_len / step, "sample_s": sample_s,
            "steps": f"{cfg.flow.steps_video}/{cfg.flow.steps_keypoint}/{cfg.flow.steps_action}"}


def meta_sizes(name: str) -> dict:
    """Parameter counts and bf16 saved-activation bytes (batch 1) on the meta device."""
    cfg = load_preset(name)
    with torch.device("meta"):
        model = SkelWAM(cfg).to(torch.bfloat16)
        data = random_batch(cfg, 1, torch.bfloat16, "meta")
    params = {id(p) for p in model.parameters()}
    saved = {}

    def pack(t):
        if id(t) not in params:
            saved[id(t)] = (t, t.numel() * t.element_size())   # keep t alive so ids stay unique
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        model.losses(data, TrainMode.JOINT)
    total = param_count(model)
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    return {"preset": name, "S": cfg.seq_len, "video": param_count(model.mot.video),
            "keypoint": param_count(model.mot.keypoint), "action": param_count(model.action_expert),
            "total": total, "activations_gib": sum(b for _, b in saved.values()) / GIB,
            "train_state_gib": trainable * 16 / GIB}   # fp32 weights + grads + two Adam moments


def gpu_smoke() -> dict | None:
    """bf16 forward + backward of paper_real at full width with 2 layers; None without CUDA."""
    if not torch.cuda.is_available():
        return None
    base = load_preset("paper_real")
    cfg = base.with_(video=replace(base.video, num_layers=2))
    device = torch.device("cuda")
    torch.manual_seed(0)
    model = SkelWAM(cfg).to(device=device, dtype=torch.bfloat16)
    data = random_batch(cfg, 1, torch.bfloat16, device)
    times = []
    torch.cuda.reset_peak_memory_stats()
    for i in range(4):
        torch.cuda.synchronize()
        start = time.perf_counter()
        model.losses(data, TrainMode.JOINT).total.backward()
        torch.cuda.synchronize()
        if i >= 1:
            times.append(time.perf_counter() - start)
        model.zero_grad(set_to_none=True)
    return {"device": torch.cuda.get_device_name(), "layers": 2, "params": param_count(model),
            "fwd_bwd_s": statistics.median(times), "peak_gib": torch.cuda.max_memory_allocated() / GIB}


def render(cpu: list[dict], meta: list[dict], gpu: dict | None, threads: int) -> str:
    lines = ["### Model step (`benchmarks/model_step.py`)", "",
             f"Run {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC; torch {torch.__version__}; "
             f"{platform.machine()}, {os.cpu_count()} CPUs visible, {threads} torch threads (shared machine: "
             "CPU times are indicative).", "",
             "CPU, one JOINT training step (L_V + 2 L_K + 2 L_a, backward, AdamW) and one V -> K -> A sample:", "",
             "| preset | batch | S | MoT params | AE params | step (s) | MoT tokens/s | sample (s) | steps V/K/A |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in cpu:
        lines.append(f"| {r['preset']} | {r['batch']} | {r['S']} | {r['mot_params'] / 1e3:.0f}k | "
                     f"{r['ae_params'] / 1e3:.0f}k | {r['step_s']:.3f} | {r['tokens_per_s']:.0f} | "
                     f"{r['sample_s']:.3f} | {r['steps']} |")
    lines += ["", "Paper presets on the meta device (no memory allocated). Activations: bytes saved for "
              "backward by one JOINT step, bf16, batch 1, no gradient checkpointing (parameters excluded). "
              "Train state: fp32 weights + grads + AdamW moments (16 B per trainable parameter).", "",
              "| preset | S | Video Expert | Keypoint Expert | Action Expert | total | activations (GiB) "
              "| train state (GiB) |",
              "|---|---|---|---|---|---|---|---|"]
    for r in meta:
        lines.append(f"| {r['preset']} | {r['S']} | {r['video'] / 1e9:.3f}B | {r['keypoint'] / 1e9:.3f}B | "
                     f"{r['action'] / 1e9:.3f}B | {r['total'] / 1e9:.3f}B | {r['activations_gib']:.1f} | "
                     f"{r['train_state_gib']:.1f} |")
    lines.append("")
    if gpu is None:
        lines.append("GPU: skipped (no CUDA device here; no GPU machine was lent to this task). Where one is, "
                     "the script runs one bf16 forward + backward of paper_real at full width with 2 layers "
                     "and records time and peak memory.")
    else:
        lines.append(f"GPU ({gpu['device']}): paper_real at full width, {gpu['layers']} layers, bf16, batch 1: "
                     f"{gpu['params'] / 1e9:.2f}B params, forward + backward {gpu['fwd_bwd_s']:.3f} s, "
                     f"peak memory {gpu['peak_gib']:.1f} GiB.")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5, help="timed CPU steps per preset (after 2 warm-up)")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    parser.add_argument("--no-write", action="store_true", help="print only; leave docs/benchmarks.md alone")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cpu = [cpu_step(name, args.steps) for name in ("tiny", "small")]
    meta = [meta_sizes(name) for name in ("paper_real", "paper_sim")]
    gpu = gpu_smoke()
    text = render(cpu, meta, gpu, args.threads)
    print(text)
    if not args.no_write:
        write_section("model_step", text)
        print(f"\nwrote the model_step section of {DOC.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
