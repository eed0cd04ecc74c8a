"""Datasets made by the real stages from the fixtures, and two tiny training runs, shared by
the training tests (built once per session).

- robot: a 3 s bimanual FR3 + XHand ROS 2 MCAP (``make_demo_bag``) -> ``ingest-robot``
  -> ``render-overlay`` (128 x 128, resized to the tiny preset's 64 x 64 by the cache);
- human: the bundled MediaPipe test clip (fixtures/human) -> ``lift-human`` -> ``render-overlay``.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from train_configs import cotrain_config, joint_config

torch.set_num_threads(1)  # the test machine is shared: one thread avoids oversubscription


@pytest.fixture(scope="session")
def datasets(_stage_datasets, tmp_path_factory) -> dict[str, Path]:
    """Copies of the session's stage-made datasets with 128 x 128 overlays."""
    import shutil

    from skelpipe.stages.render_overlay import RenderOverlayConfig
    from skelpipe.stages.render_overlay import run_render_overlay as render

    root = tmp_path_factory.mktemp("train_data")
    for name in ("robot", "human"):
        shutil.copytree(_stage_datasets[name], root / name, symlinks=True)
        render(RenderOverlayConfig(root / name, width=128, height=128, quiet=True))
    return {"robot": root / "robot", "human": root / "human"}


@pytest.fixture(scope="session")
def joint_run(datasets, tmp_path_factory):
    from skelwam_model.training.train import train
    out = tmp_path_factory.mktemp("runs") / "joint"
    return train(joint_config(datasets["robot"], out))


@pytest.fixture(scope="session")
def cotrain_run(datasets, tmp_path_factory):
    from skelwam_model.training.train import train
    out = tmp_path_factory.mktemp("runs") / "cotrain"
    return train(cotrain_config(datasets["robot"], datasets["human"], out))



@pytest.fixture(scope="session")
def robot_split(tmp_path_factory) -> dict[str, Path]:
    """Robot datasets of different 2 s episodes (synthetic FR3 + XHand ROS 2 MCAPs -> ingest-robot
    -> render-overlay at 128 x 128): ``train`` (seeds 1, 2) and ``heldout`` (seed 3)."""
    from skelpipe.robot.synth import SynthSpec, write_synthetic_bag
    from skelpipe.stages.ingest_robot import IngestRobotConfig
    from skelpipe.stages.ingest_robot import run_ingest_robot as ingest
    from skelpipe.stages.render_overlay import RenderOverlayConfig
    from skelpipe.stages.render_overlay import run_render_overlay as render

    root = tmp_path_factory.mktemp("robot_split")
    out = {}
    for name, seeds in (("train", (1, 2)), ("heldout", (3,))):
        bags = [write_synthetic_bag(root / f"bag{s}", SynthSpec(embodiment="fr3_xhand", fmt="ros2_mcap",
                                                                duration_s=2.0, width=480, height=360, seed=s)).path
                for s in seeds]
        out[name] = root / name
        ingest(IngestRobotConfig(bags=tuple(bags), embodiment="fr3_xhand", out=out[name], task="stack cups",
                                 quiet=True, workers=1))
        render(RenderOverlayConfig(out[name], width=128, height=128, quiet=True, workers=1))
    return out
