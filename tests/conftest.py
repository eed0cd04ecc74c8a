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
def human_dataset(tmp_path_factory) -> Path:
    """A human dataset made by the lift-human stage from the bundled clip (MediaPipe)."""
    from skelpipe.stages.lift_human import lift_demo

    root = tmp_path_factory.mktemp("stage-datasets") / "human"
    lift_demo(root, quiet=True)
    return root
