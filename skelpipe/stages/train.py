"""``skelpipe train``: train Skel-WAM on skelpipe datasets (robot-only ``joint`` or ``cotrain``).

The loop lives in :mod:`skelwam_model.training.train`; this stage adds the status lines and the
``demo`` helper used by ``skelpipe demo`` (a few steps and one prediction).
"""

from __future__ import annotations

import json
from pathlib import Path

from skelwam_model.data.cache import EncoderSpec
from skelwam_model.inference.predict import PredictConfig
from skelwam_model.modeling.config import DEFAULT_THREADS
from skelwam_model.training.train import Parallel, TrainConfig, TrainingMode, TrainResult, train

from ..dataset.reader import DatasetReader
from ..errors import BadDataset
from ..progress import echo
from .predict import run_predict as predict

__all__ = ["TrainConfig", "TrainResult", "TrainingMode", "Parallel", "EncoderSpec", "DEFAULT_THREADS", "run_train", "demo"]


def run_train(cfg: TrainConfig) -> TrainResult:
    """Train (or resume) and report, per stage, the fixed-batch eval loss at its first and last check."""
    for root in (*cfg.robot, *cfg.human):
        if Path(root).is_dir() and (Path(root) / "meta" / "info.json").is_file() and DatasetReader(root).num_episodes == 0:
            raise BadDataset(root, "the dataset has no episodes: nothing to train on")
    result = train(cfg)
    evals: dict[str, list[float]] = {}
    metrics = result.run / "metrics.jsonl"
    if metrics.is_file():
        for line in metrics.read_text().splitlines():
            row = json.loads(line)
            if row.get("kind") == "eval":
                evals.setdefault(row["stage"], []).append(row["loss"])
    stages = ", ".join(f"{stage} {v[0]:.4f} -> {v[-1]:.4f}" for stage, v in evals.items())
    echo(f"{result.run}: {result.steps_done}/{result.total_steps} steps; eval loss {stages or 'n/a'}; "
         f"curves in {result.run / 'loss_curves.png'}", cfg.quiet)
    return result


def demo(robot: Path, human: Path | None, out: Path, steps: int = 20, quiet: bool = True) -> dict[str, Path]:
    """A few tiny-preset training steps (cotrain when ``human`` is given) and one prediction on
    episode 0 of ``robot`` at frame 0. Returns {"run", "rrd", "npz", "json", "video"}."""
    out = Path(out)
    cfg = TrainConfig(robot=(Path(robot),), human=(Path(human),) if human else (), out=out, preset="tiny",
                      mode=TrainingMode.COTRAIN if human else TrainingMode.JOINT, steps=steps,
                      action_steps=steps, batch_size=2, lr=1e-3, checkpoint_every=max(steps, 1),
                      resume=(out / "run.json").is_file(), quiet=quiet)
    result = run_train(cfg)
    pred = predict(PredictConfig(out, Path(robot), 0, 0, out / "prediction.rrd", quiet=True))  # one line below
    echo(f"prediction: {pred.files['rrd']} (keypoints {tuple(pred.keypoints.shape)}, actions "
         f"{tuple(pred.actions.shape)})", quiet)
    return {"run": result.run, **pred.files}
