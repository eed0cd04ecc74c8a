"""``skelpipe evaluate``: batched open-loop evaluation of a trained run on dataset episodes.

The evaluation lives in :mod:`skelwam_model.inference.evaluate` (metric math in
:mod:`skelwam_model.inference.metrics`); this stage adds the progress bar, the summary lines and,
with ``rrd``, the worst anchors' predictions (``worst/*.rrd`` beside their .npz / .json / video).
"""

from __future__ import annotations

from pathlib import Path

from skelwam_model.inference.config import EvaluateConfig, parse_episodes
from skelwam_model.inference.evaluate import EvalResult, anchor_seed, evaluate

from ..progress import echo, progress_bar
from .predict import PredictConfig
from .predict import run_predict as predict

__all__ = ["EvaluateConfig", "EvalResult", "parse_episodes", "run_evaluate"]


def run_evaluate(cfg: EvaluateConfig) -> EvalResult:
    """Evaluate with a progress bar; print each metric's mean and interval and the files."""
    with progress_bar(cfg.quiet) as bar:
        tasks: dict[str, int] = {}              # added when a phase starts: input errors print alone

        def progress(phase: str, done: int, total: int) -> None:
            if phase not in tasks:
                tasks[phase] = bar.add_task(phase, total=total)
            bar.update(tasks[phase], completed=done)

        result = evaluate(cfg, progress=progress)
    if cfg.rrd:
        folder = Path(result.files["json"]).parent / "worst"
        result.files["rrd"] = [record_anchor(cfg, w, folder) for w in result.worst_anchors]
    for name, m in result.metrics.items():
        lo, hi = m["ci95"]
        echo(f"{name}: {m['mean']:.4g} {m['unit']} [95 % CI {lo:.4g}, {hi:.4g}]", cfg.quiet)
    echo(f"{result.anchors} anchors in {result.seconds:.1f} s ({result.anchors_per_s:.2f} anchors/s); "
         f"{result.files['json']}, {result.files['md']}, {result.files['png']}", cfg.quiet)
    for path in result.files.get("rrd", []):
        echo(f"worst anchor: {path}", cfg.quiet)
    return result


def record_anchor(cfg: EvaluateConfig, anchor: dict, folder: Path) -> Path:
    """predict's files (.rrd beside .npz / .json / video) for one evaluated anchor, with its own seed."""
    name = f"{Path(anchor['dataset']).name}_ep{anchor['episode']}_t{anchor['anchor']}.rrd"
    seed = anchor_seed(cfg.seed, anchor["dataset_index"], anchor["episode"], anchor["anchor"])
    return predict(PredictConfig(cfg.run, Path(anchor["dataset"]), anchor["episode"], anchor["anchor"], folder / name,
                                 seed=seed, steps=cfg.steps, quiet=True)).files["rrd"]
