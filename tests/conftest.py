"""Shared test fixtures: paths to the bundled fixtures and the real third-party data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SHARED_DATA = SHARED / "data"

os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real third-party data beside the project (../shared/data); skips if absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    return SHARED_DATA


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def _stage_datasets(tmp_path_factory) -> dict[str, Path]:
    """Datasets made once per session by the real stages from the fixtures: ``robot`` (a 3 s
    bimanual FR3 + XHand ROS 2 MCAP -> ingest-robot) and ``human`` (the bundled clip -> lift-human
    with MediaPipe). Tests get copies (see ``stage_datasets``), never these."""
    from skelpipe.stages.ingest_robot import IngestRobotConfig, make_demo_bag
    from skelpipe.stages.ingest_robot import run_ingest_robot as ingest
    from skelpipe.stages.lift_human import lift_demo

    root = tmp_path_factory.mktemp("stage-datasets")
    bag = make_demo_bag(root / "bag", duration_s=3.0)
    ingest(IngestRobotConfig(bags=(bag,), embodiment="fr3_xhand", out=root / "robot", task="stack cups",
                             quiet=True))
    lift_demo(root / "human", quiet=True)
    return {"robot": root / "robot", "human": root / "human"}


@pytest.fixture
def stage_datasets(_stage_datasets, tmp_path) -> dict[str, Path]:
    """Private copies of the stage-made datasets (their live-pack symlinks are relative)."""
    import shutil

    out = {}
    for name, src in _stage_datasets.items():
        out[name] = tmp_path / name
        shutil.copytree(src, out[name], symlinks=True)
    return out
