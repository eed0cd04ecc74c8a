"""``skelpipe predict`` and ``skelpipe evaluate``'s configs (light: no torch, so the command line
is built from them quickly). Every command-line field is an option (skelpipe.config)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import field_validator

from skelpipe.config import QUIET_HELP, StageConfig, not_empty, option
from skelpipe.errors import BadConfig

from ..modeling.config import DEFAULT_THREADS

THREADS_HELP = "Torch intra-op threads (default 1, as train)."


class PredictConfig(StageConfig):
    """Options of ``skelpipe predict``. steps: (V, K, A) Euler steps, default the preset's."""

    run: Path = option(help="Training run folder.", argument=True)
    dataset: Path = option(help="Dataset with an overlay video.", short="-d")
    episode: int = option(help="Episode index (0-based).", short="-e", ge=0)
    frame: int = option(help="Anchor frame t (0-based, control steps).", short="-t", ge=0)
    out: Path | None = option(None, "Rerun .rrd file; .npz/.json/_overlay.mp4 go beside it (default "
                                    "RUN/predictions/<dataset>_ep<N>_t<T>.rrd).", short="-o")
    seed: int = option(0, "Sampler noise seed.")
    steps: tuple[int, int, int] | None = option(None, "Euler steps of the video, keypoint and action flows.", cli=False)
    quiet: bool = option(False, QUIET_HELP, short="-q")


def parse_episodes(text: Any) -> tuple[int, ...] | None:
    """``"3,5-9"`` -> (3, 5, 6, 7, 8, 9) (sorted, unique); None or "" -> None (all episodes); a
    sequence of indices (YAML, Python) as a sorted tuple."""
    if text is None or text == "" or text == ():
        return None
    if not isinstance(text, str):
        return tuple(sorted({int(i) for i in text}))
    out: set[int] = set()
    for part in text.split(","):
        try:
            lo, _, hi = part.strip().partition("-")
            first, last = int(lo), int(hi) if hi else int(lo)
        except ValueError:
            raise BadConfig(None, f"episodes: expected indices and ranges like 3,5-9, got {text!r}") from None
        if first < 0 or last < first:
            raise BadConfig(None, f"episodes: bad range {part!r} in {text!r}")
        out.update(range(first, last + 1))
    return tuple(sorted(out))


class EvaluateConfig(StageConfig):
    """Options of ``skelpipe evaluate``. steps: (V, K, A) Euler steps (default: the preset's)."""

    run: Path = option(help="Training run folder.", argument=True)
    datasets: tuple[Path, ...] = option(help="Dataset to evaluate on (repeat for several).", flag="--dataset",
                                        short="-d", cli_type="paths")
    episodes: tuple[int, ...] | None = option(None, "Episode indices of every dataset, 0-based, e.g. 3,5-9 (default: "
                                                    "all).", short="-e", cli_type="str")
    anchor_stride: int | None = option(None, "Frames between evaluated anchors (default: the clip stride s).", ge=1)
    batch_size: int = option(8, "Anchors sampled together (the numbers do not depend on it).", short="-b", ge=1)
    seed: int = option(0, "Seed of the sampler noise (per anchor) and the bootstrap.")
    out: Path | None = option(None, "Output folder for eval.json, eval.md, eval.png (default RUN/eval/<datasets>).",
                              short="-o")
    rrd: bool = option(False, "Also write Rerun recordings of the worst anchors (OUT/worst/*.rrd).")
    worst: int = option(3, "How many worst anchors --rrd records.", ge=0)
    steps: tuple[int, int, int] | None = option(None, "Euler steps of the video, keypoint and action flows.", cli=False)
    cache_dir: Path | None = option(None, "Latent caches (default: DATASET/.skelpipe/cache).")
    threads: int = option(DEFAULT_THREADS, THREADS_HELP, ge=1)
    recorded_keypoints: bool = option(False, "The Action Expert acts on the recorded future keypoints instead of the "
                                             "Keypoint Expert's (measures the Action Expert alone; needs keypoints).")
    recorded_video: bool = option(False, "The Action Expert acts on the recorded future video latents instead of the "
                                         "Video Expert's.")
    quiet: bool = option(False, QUIET_HELP, short="-q")

    _some = field_validator("datasets")(not_empty("dataset"))

    @field_validator("episodes", mode="before")
    @classmethod
    def _episodes(cls, value: Any) -> Any:
        try:
            return parse_episodes(value)
        except BadConfig as exc:
            raise ValueError(exc.problem.removeprefix("episodes: ")) from None


__all__ = ["EvaluateConfig", "PredictConfig", "THREADS_HELP", "parse_episodes"]
