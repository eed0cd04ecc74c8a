"""``skelpipe push``: a packed dataset to a Hugging Face Hub dataset repository
(:mod:`skelpipe.dataset.publish`)."""

from __future__ import annotations

from functools import partial

from ..dataset.publish import PushResult, push
from ..progress import echo
from .configs import PushConfig


def run_push(cfg: PushConfig) -> PushResult:
    """Validate ``cfg.dataset`` and upload it to ``cfg.repo_id``; prints where it went."""
    if cfg.quiet:
        from huggingface_hub.utils import disable_progress_bars

        disable_progress_bars()
    say = partial(echo, quiet=cfg.quiet)
    result = push(cfg.dataset, cfg.repo_id, private=cfg.private, revision=cfg.revision, license=cfg.license,
                  echo=say)
    commits = [c for c in result.commits if c]
    where = f"{result.url} (branch {result.revision}, tagged {result.tag})"
    if commits:
        say(f"{cfg.dataset}: pushed to {where}, which now holds its {len(result.files)} files ({len(commits)} "
            f"commit{'s' * (len(commits) != 1)}; the last: {commits[-1]})")
    else:
        say(f"{cfg.dataset}: {where} already holds these {len(result.files)} files; nothing pushed")
    return result
