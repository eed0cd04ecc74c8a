"""``skelpipe push`` end to end (issue 23): the command runs as a subprocess whose real
``huggingface_hub`` client talks HTTP (``HF_ENDPOINT``) to a local Hub (:mod:`.local_hub`) that
records every request. The files the server ends up holding are the dataset's files, byte for byte
(README.md, meta/, data/, videos/; never the work area); a rerun sends nothing; an upload broken
off by the server fails with one line and its rerun completes without resending what was
committed; bad input is one line, exit 2, before anything is committed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from skelpipe.synthetic import SyntheticEpisode, write_synthetic

from .local_hub import TOKEN, LocalHub

EPISODES = [SyntheticEpisode(6, 0), SyntheticEpisode(9, 1)]


@pytest.fixture
def dataset(tmp_path) -> Path:
    return write_synthetic(tmp_path / "d", EPISODES).root


def dataset_files(root: Path) -> dict[str, bytes]:
    """What a reader of the dataset folder sees: the card and the LeRobot layout, path -> bytes."""
    out = {"README.md": (root / "README.md").read_bytes()}
    for top in ("meta", "data", "videos"):
        for p in sorted((root / top).rglob("*")):
            if p.is_file():
                out[f"{top}/{p.relative_to(root / top).as_posix()}"] = p.read_bytes()
    return out


def push(endpoint: str, *args: str, home: Path, token: str | None = TOKEN) -> subprocess.CompletedProcess:
    """``skelpipe push ARGS`` in a fresh process pointed at ``endpoint``, logged in with ``token``
    through HF_TOKEN (None: not logged in at all; ``home`` is an empty HF_HOME)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("HF_")}
    env |= {"HF_ENDPOINT": endpoint, "HF_HOME": str(home), "HF_HUB_OFFLINE": "0", "HF_HUB_DISABLE_TELEMETRY": "1"}
    if token is not None:
        env["HF_TOKEN"] = token
    return subprocess.run([sys.executable, "-m", "skelpipe.cli", "push", *args], capture_output=True, text=True,
                          env=env, timeout=300)


def one_error_line(out: subprocess.CompletedProcess) -> str:
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and lines[0].startswith("skelpipe: error: "), out.stderr
    return lines[0]


def one_error_line_after_status(out: subprocess.CompletedProcess) -> str:
    """The error line of a push that had started (its first line says what it is pushing)."""
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 2 and "pushing" in lines[0], out.stderr
    assert lines[1].startswith("skelpipe: error: ") and "Traceback" not in out.stderr, out.stderr
    return lines[1]


def test_push_sends_exactly_the_dataset_files_and_a_rerun_sends_nothing(dataset, tmp_path):
    with LocalHub() as hub:
        out = push(hub.endpoint, str(dataset), "--repo-id", "lab/tabletop", "--private", home=tmp_path / "hf")
        assert out.returncode == 0, out.stderr
        assert hub.unknown == []
        files = dataset_files(dataset)
        assert {"README.md", "meta/info.json", "meta/tasks.parquet", "meta/episodes/chunk-000/file-000.parquet",
                "data/chunk-000/file-000.parquet"} <= set(files) and any(p.endswith(".mp4") for p in files)
        assert hub.files("lab/tabletop") == files                      # the bytes, and nothing of .skelpipe/
        assert hub.repos["lab/tabletop"].private
        # the data and videos are committed before the metadata that describes them
        first, second = hub.commits
        assert {p.split("/")[0] for p in first.added} == {"data", "videos"}
        assert set(second.added) == {p for p in files if p.startswith("meta/")} | {"README.md"}
        assert "pushed to" in out.stderr and "lab/tabletop" in out.stderr
        # LeRobotDataset(repo_id) loads the commit its codebase version's tag names
        repo = hub.repos["lab/tabletop"]
        assert repo.tags == {json.loads(files["meta/info.json"])["codebase_version"]: repo.heads["main"]}

        seen = len(hub.requests)
        again = push(hub.endpoint, str(dataset), "--repo-id", "lab/tabletop", home=tmp_path / "hf")
        assert again.returncode == 0, again.stderr
        assert len(hub.commits) == 2 and "nothing pushed" in again.stderr
        assert hub.files("lab/tabletop") == files and repo.tags == {"v3.0": repo.heads["main"]}
        assert not [r for r in hub.requests[seen:] if "/tag/" in r]                  # the tag is left as it is


def test_push_to_an_existing_repo_mirrors_the_layout_on_a_new_branch_with_another_license(dataset, tmp_path):
    from huggingface_hub import DatasetCard

    with LocalHub() as hub:
        assert push(hub.endpoint, str(dataset), "--repo-id", "lab/tabletop", home=tmp_path / "hf").returncode == 0
        stale = "data/chunk-000/file-007.parquet"          # of an earlier pack that rolled its files otherwise
        main = hub.repos["lab/tabletop"].branches["main"]
        main |= {stale: b"old frames", "notes/lab.txt": b"the user's own"}
        out = push(hub.endpoint, str(dataset), "--repo-id", "lab/tabletop", "--revision", "cc-by",
                   "--license", "cc-by-4.0", home=tmp_path / "hf")
        assert out.returncode == 0, out.stderr
        files = dataset_files(dataset)
        got = hub.files("lab/tabletop", "cc-by")
        assert stale not in got and got["notes/lab.txt"] == b"the user's own"        # mirrored, the rest left alone
        del got["notes/lab.txt"]
        assert set(got) == set(files) and all(got[p] == files[p] for p in files if p != "README.md")
        local, pushed = DatasetCard(files["README.md"].decode()), DatasetCard(got["README.md"].decode())
        assert local.data.license == "apache-2.0" and pushed.data.license == "cc-by-4.0"
        assert {**local.data.to_dict(), "license": "cc-by-4.0"} == pushed.data.to_dict() and local.text == pushed.text
        assert stale in hub.files("lab/tabletop", "main")                              # main untouched
        repo = hub.repos["lab/tabletop"]
        assert repo.tags == {"v3.0": repo.heads["cc-by"]} != {"v3.0": repo.heads["main"]}  # as LeRobot's push
        assert hub.unknown == []


def test_an_upload_broken_off_fails_in_one_line_and_its_rerun_completes_it(dataset, tmp_path):
    failures = []

    def break_off(commit):                       # the metadata commit is refused once
        if "meta/info.json" in commit.added and not failures:
            failures.append(commit)
            return 400, "simulated: the commit was refused"
        return None

    with LocalHub() as hub:
        hub.fail_commit = break_off
        out = push(hub.endpoint, str(dataset), "--repo-id", "lab/tabletop", home=tmp_path / "hf")
        line = one_error_line_after_status(out)
        assert "simulated: the commit was refused" in line and "rerun" in line
        files = dataset_files(dataset)
        assert set(hub.files("lab/tabletop")) == {p for p in files if p.split("/")[0] in ("data", "videos")}
        committed = len(hub.commits)

        again = push(hub.endpoint, str(dataset), "--repo-id", "lab/tabletop", home=tmp_path / "hf")
        assert again.returncode == 0, again.stderr
        assert hub.files("lab/tabletop") == files
        resumed = hub.commits[committed:]               # only what was missing is sent again
        assert [set(c.added) for c in resumed] == [{p for p in files if p.split("/")[0] not in ("data", "videos")}]


def test_bad_input_is_one_line_and_nothing_is_committed(dataset, tmp_path):
    broken = tmp_path / "broken"
    write_synthetic(broken, EPISODES)
    info = broken / "meta" / "info.json"
    info.write_text(json.dumps(json.loads(info.read_text()) | {"total_frames": 1}))
    (tmp_path / "empty").mkdir()
    unpacked = tmp_path / "unpacked"                      # packed by another skelpipe version
    write_synthetic(unpacked, EPISODES)
    manifest = unpacked / ".skelpipe" / "current" / "pack.json"
    manifest.write_text(json.dumps(json.loads(manifest.read_text()) | {"skelpipe_version": "0.0.1"}))
    home = tmp_path / "hf"
    with LocalHub() as hub:
        cases = [
            (push(hub.endpoint, str(dataset), "--repo-id", "tabletop", home=home), "repo-id: ORG/NAME"),
            (push(hub.endpoint, str(dataset), "--repo-id", "lab/table--top", home=home), "repo-id: ORG/NAME"),
            (push(hub.endpoint, str(dataset), "--repo-id", "lab/t", "--revision", "a..b", home=home),
             "revision: a git branch name"),
            (push(hub.endpoint, str(dataset), "--repo-id", "lab/t", home=home, token=None), "run `hf auth login`"),
            (push(hub.endpoint, str(broken), "--repo-id", "lab/t", home=home),
             "is not a valid LeRobot v3.0 dataset: total_frames"),
            (push(hub.endpoint, str(tmp_path / "empty"), "--repo-id", "lab/t", home=home), "is not a skelpipe dataset"),
            (push(hub.endpoint, str(unpacked), "--repo-id", "lab/t", home=home), "run `skelpipe pack"),
        ]
        for out, expected in cases:
            assert expected in one_error_line(out), (expected, out.stderr)
        refused = push(hub.endpoint, str(dataset), "--repo-id", "lab/t", home=home, token="not-the-token")
        assert "refused the token (401 Unauthorized)" in one_error_line_after_status(refused)
        assert hub.commits == [] and hub.repos == {}
    down = push(hub.endpoint, str(dataset), "--repo-id", "lab/t", home=home)     # the server is gone
    assert "rerun the same command" in one_error_line_after_status(down)
