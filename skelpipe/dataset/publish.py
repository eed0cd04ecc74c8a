"""Publish a packed dataset to a Hugging Face Hub dataset repository (``skelpipe push``).

What is sent is the LeRobot v3 layout a reader of the dataset folder sees: ``README.md`` (the
card), ``meta/``, ``data/`` and ``videos/`` of the live pack, never the work area
(``.skelpipe/``). The remote ``meta/``, ``data/`` and ``videos/`` are made to equal the local ones:
a remote file there that the dataset no longer has (a re-pack rolled its files differently) is
deleted in the same commit, so ``data/*/*.parquet`` never mixes two packs. Other remote files
(``.gitattributes``, files of the user's own) are left alone.

The pushed commit is then tagged with the dataset's codebase version (``v3.0``; an existing tag of
that name is moved), as LeRobot's own ``push_to_hub`` does: ``LeRobotDataset(repo_id)`` loads the
commit that tag names and refuses a repository without it.

The upload is ``HfApi.upload_folder``, which (huggingface_hub >= 1.20 with ``hf_xet``) streams the
files, commits a large folder in several commits and resumes an interrupted upload when run
again: files already committed are skipped, uploaded chunks are deduplicated. It runs in two
steps, the data and videos first and then ``meta/`` and the card, so a repository whose upload was
interrupted never holds metadata describing data it does not have. The dataset's shared lock is
held throughout (a pack cannot replace the files being sent).
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import BadConfig, BadDataset, SkelpipeError
from .card import CARD_NAME, with_license
from .pack import LIVE_DIRS, current_pack, is_up_to_date
from .validate import validate
from .work import Dataset

#: the two commits of a push: (what, repo paths uploaded, remote paths mirrored: stale ones deleted)
STEPS = (("data and videos", ["data/*", "videos/*"], ["data/*", "videos/*"]),
         ("meta and card", ["meta/*", CARD_NAME], ["meta/*"]))
LOGIN_HINT = "run `hf auth login` (or set HF_TOKEN) and rerun"


class PushFailed(SkelpipeError):
    """The Hub refused or broke off the upload; a rerun of the same command resumes it."""


@dataclass(frozen=True)
class PushResult:
    """url: the repository's page; revision: the branch; files: repo path -> size in bytes;
    commits: the commit URL of each step (None where nothing had changed); tag: the codebase
    version tag now on the branch's head."""

    url: str
    revision: str
    files: dict[str, int]
    commits: tuple[str | None, ...] = field(default=())
    tag: str = ""


def hub_token() -> str:
    """The user's Hub token (``HF_TOKEN`` or the saved ``hf auth login``); BadConfig without one."""
    from huggingface_hub import get_token

    token = get_token()
    if not token:
        raise BadConfig(None, f"not logged in to the Hugging Face Hub: {LOGIN_HINT}")
    return token


def published_files(ds: Dataset) -> dict[str, Path]:
    """Repo path -> local file of everything a push sends: the live pack's ``meta/``, ``data/`` and
    ``videos/``, and the dataset's card (``README.md``: skelpipe's link into the pack, or a card of
    the user's own)."""
    pack = current_pack(ds)
    if pack is None or not pack.is_dir():
        raise BadDataset(ds.root, f"has no packed layout yet: run `skelpipe pack {ds.root}`")
    files: dict[str, Path] = {}
    for top in LIVE_DIRS:
        for dirpath, dirnames, filenames in os.walk(pack / top):
            dirnames.sort()
            for name in sorted(filenames):
                path = Path(dirpath) / name
                files[path.relative_to(pack).as_posix()] = path
    card = ds.root / CARD_NAME
    files[CARD_NAME] = card.resolve() if card.is_file() else pack / CARD_NAME
    return files


def check_publishable(ds: Dataset) -> None:
    """BadDataset unless the live pack holds every finished episode and validates as LeRobot v3.0."""
    pack = current_pack(ds)
    if pack is not None and (pack / "pack.json").is_file() and not is_up_to_date(ds):
        raise BadDataset(ds.root, "the live pack is not up to date with the finished episodes (after --shard runs, "
                                  f"or packed by another skelpipe version): run `skelpipe pack {ds.root}` first")
    errors = validate(ds.root)
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise BadDataset(ds.root, f"is not a valid LeRobot v3.0 dataset: {errors[0]}{more}; see "
                                  f"`skelpipe validate {ds.root}`")


def _stage(files: dict[str, Path], into: Path, card_text: str | None) -> None:
    """The files as one folder of links (what ``upload_folder`` walks); the card written out when
    its text is given (another license), else linked too."""
    for rel, src in files.items():
        dest = into / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        if rel == CARD_NAME and card_text is not None:
            dest.write_text(card_text)
        else:
            os.symlink(src.resolve(), dest)


def push(root: str | Path, repo_id: str, private: bool = False, revision: str | None = None,
         license: str | None = None, echo: Callable[[str], Any] = print) -> PushResult:
    """Validate the dataset at ``root`` and upload it to the Hub dataset repository ``repo_id``
    (created if missing; ``private`` only then) on branch ``revision`` (created if missing).
    ``license``: the Hub license id the pushed card carries instead of its own. Raises BadConfig
    (no login), BadDataset (not packed or not valid), PushFailed (the Hub's refusal, one line)."""
    from huggingface_hub import HfApi, constants

    from .. import __version__

    token = hub_token()
    ds = Dataset.open(root)
    with ds.lock(shared=True):
        check_publishable(ds)
        files = published_files(ds)
        sizes = {rel: p.stat().st_size for rel, p in files.items()}
        card_text = None                         # the card as it is, unless another license changes it
        if license is not None:
            card = files[CARD_NAME].read_text()
            if with_license(card, license) != card:
                card_text = with_license(card, license)
                sizes[CARD_NAME] = len(card_text.encode())
        api = HfApi(token=token, library_name="skelpipe", library_version=__version__)
        branch = revision or constants.DEFAULT_REVISION
        where = f"{api.endpoint}/datasets/{repo_id}"
        echo(f"{ds.root}: pushing {len(files)} files ({sum(sizes.values()) / 1e6:.1f} MB) to {where} "
             f"(branch {branch})")
        commits = []
        with tempfile.TemporaryDirectory(prefix="skelpipe-push-") as tmp, _no_unchanged_warning():
            _stage(files, Path(tmp), card_text)
            try:
                url = str(api.create_repo(repo_id, repo_type="dataset", private=True if private else None,
                                          exist_ok=True))
                if revision is not None:
                    api.create_branch(repo_id, branch=revision, repo_type="dataset", exist_ok=True)
                for what, allow, mirror in STEPS:
                    before = _head(api, repo_id, branch)
                    info = api.upload_folder(repo_id=repo_id, repo_type="dataset", folder_path=tmp, revision=revision,
                                             allow_patterns=allow, delete_patterns=mirror,
                                             commit_message=f"skelpipe push: {what}")
                    commits.append(info.commit_url if info.oid != before else None)
                tag = json.loads(files["meta/info.json"].read_text())["codebase_version"]
                _move_tag(api, repo_id, branch, tag)
            except SkelpipeError:
                raise
            except Exception as exc:  # the Hub's refusal, or the connection broke off: one line
                raise PushFailed(where, _reason(exc)) from None
    return PushResult(url.rstrip("/"), branch, sizes, tuple(commits), tag)


@contextmanager
def _no_unchanged_warning() -> Iterator[None]:
    """Without the client's "No files have been modified since last commit" warning: a step with
    nothing new is the normal case of a rerun (the summary line says what changed)."""
    logger = logging.getLogger("huggingface_hub._upload_pipeline")

    def keep(record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("No files have been modified")

    logger.addFilter(keep)
    try:
        yield
    finally:
        logger.removeFilter(keep)


def _move_tag(api: Any, repo_id: str, branch: str, tag: str) -> None:
    """Point the tag ``tag`` at the head of ``branch`` (LeRobot resolves the dataset's codebase
    version to this tag); nothing is done when it points there already."""
    head = _head(api, repo_id, branch)
    tags = {t.name: t.target_commit for t in api.list_repo_refs(repo_id, repo_type="dataset").tags}
    if tags.get(tag) == head:
        return
    if tag in tags:
        api.delete_tag(repo_id, tag=tag, repo_type="dataset")
    api.create_tag(repo_id, tag=tag, revision=branch, repo_type="dataset")


def _head(api: Any, repo_id: str, branch: str) -> str | None:
    """The commit the branch points at (None for a repository without one)."""
    return api.repo_info(repo_id, repo_type="dataset", revision=branch).sha


def _reason(exc: Exception) -> str:
    """What went wrong, and what to do: the HTTP status and the Hub's message, or the exception."""
    from huggingface_hub.errors import HfHubHTTPError, OfflineModeIsEnabled

    if isinstance(exc, OfflineModeIsEnabled):
        return "HF_HUB_OFFLINE is set: unset it to push"
    resume = "; rerun the same command to resume (files already committed are skipped)"
    if isinstance(exc, HfHubHTTPError):
        status = getattr(exc.response, "status_code", None)
        if status == 401:
            return f"the Hub refused the token (401 Unauthorized): {LOGIN_HINT}"
        if status == 403:
            resume = " (does the token have write access to this namespace?)"
        message = " ".join(str(exc).split())
        return (message if status is None or str(status) in message else f"{status}: {message}") + resume
    return " ".join(f"{exc.__class__.__name__}: {exc}".split()) + resume


__all__ = ["PushFailed", "PushResult", "check_publishable", "hub_token", "published_files", "push"]
