"""Shared world objects for the benchmark tests (built once per session: URDF parsing is slow)."""

from __future__ import annotations

import pytest
import torch

from skelpipe.bench.hands import HumanHand
from skelpipe.bench.robot import WorldRobot
from skelpipe.bench.script import Planner
from skelpipe.bench.world import default_rig
from skelpipe.robot.embodiment import load_embodiment

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def robot():
    return WorldRobot(load_embodiment("fr3_xhand"))


@pytest.fixture(scope="session")
def rig():
    return default_rig()


@pytest.fixture(scope="session")
def robot_planner(robot):
    return Planner(robot.hand, 0.045, 10)


@pytest.fixture(scope="session")
def human_planner():
    return Planner(HumanHand(0.18), 0.045, 10)
