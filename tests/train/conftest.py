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

from skelpipe.errors import MissingDependency

torch.set_num_threads(1)  # the test machine is shared: one thread avoids oversubscription

JOINT_STEPS = 50
COTRAIN_STEPS = (30, 20)


def joint_config(robot: Path, out: Path, **kw):
    from skelwam_model.train import TrainConfig
    base = dict(robot=(robot,), out=out, preset="tiny", mode="joint", steps=JOINT_STEPS, batch_size=4,
                lr=1e-3, checkpoint_every=25, seed=0, quiet=True)
    base.update(kw)
    return TrainConfig(**base)


def cotrain_config(robot: Path, human: Path, out: Path, **kw):
    from skelwam_model.train import TrainConfig
    base = dict(robot=(robot,), human=(human,), out=out, preset="tiny", mode="cotrain", steps=COTRAIN_STEPS[0],
                action_steps=COTRAIN_STEPS[1], ratio=(2, 1), batch_size=3, lr=1e-3, checkpoint_every=10,
                seed=0, quiet=True)
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(scope="session")
def datasets(tmp_path_factory) -> dict[str, Path]:
    from skelpipe.stages.ingest_robot import IngestRobotConfig, make_demo_bag
    from skelpipe.stages.ingest_robot import run as ingest
    from skelpipe.stages.lift_human import lift_demo
    from skelpipe.stages.render_overlay import RenderOverlayConfig
    from skelpipe.stages.render_overlay import run as render

    root = tmp_path_factory.mktemp("train_data")
    bag = make_demo_bag(root / "bag", duration_s=3.0)
    ingest(IngestRobotConfig(bags=(bag,), embodiment="fr3_xhand", out=root / "robot", task="stack cups",
                             quiet=True))
    try:
        lift_demo(root / "human", quiet=True)
    except MissingDependency as exc:
        pytest.skip(f"human lift needs the hands extra: {exc}")
    for name in ("robot", "human"):
        render(RenderOverlayConfig(root / name, width=128, height=128, quiet=True))
    return {"robot": root / "robot", "human": root / "human"}


@pytest.fixture(scope="session")
def joint_run(datasets, tmp_path_factory):
    from skelwam_model.train import train
    out = tmp_path_factory.mktemp("runs") / "joint"
    return train(joint_config(datasets["robot"], out))


@pytest.fixture(scope="session")
def cotrain_run(datasets, tmp_path_factory):
    from skelwam_model.train import train
    out = tmp_path_factory.mktemp("runs") / "cotrain"
    return train(cotrain_config(datasets["robot"], datasets["human"], out))
