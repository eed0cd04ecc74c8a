"""The run's metrics log (``metrics.jsonl``, one JSON object per line) and its loss-curve plot."""

from __future__ import annotations

import json
from pathlib import Path

from skelpipe.dataset.files import atomic_write_text as atomic_text


def read_metrics(run: Path) -> list[dict]:
    path = Path(run) / "metrics.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def plot_losses(run: Path) -> Path:
    """Training losses (and evaluation points) per stage against the global step -> PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_metrics(run)
    train = [r for r in rows if r["kind"] == "train"]
    evals = [r for r in rows if r["kind"] == "eval"]
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=100)
    for term, colour in (("loss", "black"), ("video", "tab:blue"), ("keypoint", "tab:orange"),
                         ("action", "tab:green")):
        pts = [(r["step"], r[term]) for r in train if r[term] > 0]
        if pts:
            ax.plot(*zip(*pts), color=colour, lw=1.0 if term != "loss" else 1.6, label=term)
        epts = [(r["step"], r[term]) for r in evals if r[term] > 0]
        if epts:
            ax.plot(*zip(*epts), "o", color=colour, ms=4)
    for r in train:
        if r.get("stage_start"):
            ax.axvline(r["step"] - 0.5, color="grey", ls="--", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("flow-matching loss (lines: train, dots: fixed eval batch)")
    ax.set_title(Path(run).name)
    ax.legend(loc="upper right")
    fig.tight_layout()
    out = Path(run) / "loss_curves.png"
    fig.savefig(out)
    plt.close(fig)
    return out


def truncate_metrics(run: Path, step: int) -> None:
    """Drop log lines after ``step`` (a resumed run continues the log exactly)."""
    path = run / "metrics.jsonl"
    if path.is_file():
        keep = [line for line in path.read_text().splitlines()
                if step > 0 and line.strip() and json.loads(line)["step"] <= step]
        atomic_text(path, "".join(k + "\n" for k in keep))


def log_row(fh, row: dict) -> None:
    if fh is not None:
        fh.write(json.dumps(row) + "\n")
