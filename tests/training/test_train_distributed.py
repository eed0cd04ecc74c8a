"""The same training under ``torchrun`` with two CPU processes (gloo): DDP and FSDP2 give the same
weights, checkpoints are written once, the global batch is split across ranks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from skelwam_model.presets import load_preset
from skelwam_model.training.metrics import read_metrics

SCRIPT = """
import sys, torch
torch.set_num_threads(1)
from pathlib import Path
from skelwam_model.training.train import TrainConfig, train
robot, human, out, parallel = sys.argv[1:5]
train(TrainConfig(robot=(Path(robot),), human=(Path(human),), mode="cotrain", out=Path(out), steps=3,
                  action_steps=2, batch_size=3, lr=1e-3, checkpoint_every=3, parallel=parallel, quiet=True))
"""


def _torchrun(tmp_path: Path, datasets, parallel: str) -> Path:
    script = tmp_path / "run_train.py"
    script.write_text(SCRIPT)
    out = tmp_path / parallel
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                           str(script), str(datasets["robot"]), str(datasets["human"]), str(out), parallel],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


@pytest.mark.skipif(not torch.distributed.is_available(), reason="torch.distributed not built")
def test_ddp_and_fsdp_agree_and_split_the_batch(datasets, tmp_path):
    # warm the caches once in this process, so the two runs only read them
    from skelwam_model.data.cache import EncoderSpec, encode_datasets
    cfg = load_preset("tiny")
    encode_datasets([datasets["robot"], datasets["human"]], cfg.clip, 4, 32, 8, EncoderSpec())
    ddp = _torchrun(tmp_path, datasets, "ddp")
    fsdp = _torchrun(tmp_path, datasets, "fsdp")
    a, b = load_file(str(ddp / "model.safetensors")), load_file(str(fsdp / "model.safetensors"))
    assert a.keys() == b.keys()
    diff = {k: float((a[k] - b[k]).abs().max()) for k in a}
    assert max(v for k, v in diff.items() if not k.startswith("action_expert.")) < 1e-5
    # The Action Expert's two steps (lr 1e-3) start from MoT features that differ by float rounding
    # (~5e-7); Adam's first updates are ~lr * sign(g), so elements with near-zero gradients move
    # differently by a few % of one update (4.8e-5 measured with the 96-wide keypoint token).
    assert max(v for k, v in diff.items() if k.startswith("action_expert.")) < 1e-4
    rows = [r for r in read_metrics(ddp) if r["kind"] == "train"]
    assert [r["robot_clips"] + r["human_clips"] for r in rows] == [6] * 5     # 2 ranks x 3 clips
    assert sum(r["robot_clips"] for r in rows[:3]) == 12 and sum(r["human_clips"] for r in rows[:3]) == 6
    state = json.loads((ddp / "checkpoints" / "step_0000003" / "state.json").read_text())
    assert state["world_size"] == 2 and state["sampler"]["draws"] == 3 * 3 * 2
    mot_end = load_file(str(fsdp / "checkpoints" / "step_0000003" / "model.safetensors"))
    assert all(torch.equal(mot_end[k], b[k]) for k in b if k.startswith("mot."))
