"""The two tiny training configs the training tests share (a module with its own name, so that
``from train_configs import ...`` finds it whichever test folders one pytest call collects)."""

from __future__ import annotations

from pathlib import Path

JOINT_STEPS = 50
COTRAIN_STEPS = (30, 20)


def joint_config(robot: Path, out: Path, **kw):
    from skelwam_model.training.train import TrainConfig
    base = dict(robot=(robot,), out=out, preset="tiny", mode="joint", steps=JOINT_STEPS, batch_size=4,
                lr=1e-3, checkpoint_every=25, seed=0, quiet=True)
    base.update(kw)
    return TrainConfig(**base)


def cotrain_config(robot: Path, human: Path, out: Path, **kw):
    from skelwam_model.training.train import TrainConfig
    base = dict(robot=(robot,), human=(human,), out=out, preset="tiny", mode="cotrain", steps=COTRAIN_STEPS[0],
                action_steps=COTRAIN_STEPS[1], ratio=(2, 1), batch_size=3, lr=1e-3, checkpoint_every=10,
                seed=0, quiet=True)
    base.update(kw)
    return TrainConfig(**base)
