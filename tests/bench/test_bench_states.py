"""The protocol's initial states: the benchmark's and the validation ones are fixed and apart."""

import numpy as np

from skelpipe.bench.protocol import TransferConfig, rollout_states, world_objects
from skelpipe.bench.world import WORKSPACE_X, WORKSPACE_Y


def test_validation_states_are_reproducible_and_not_the_benchmarks(tmp_path):
    cfg = TransferConfig(out=tmp_path)
    _, _, planner = world_objects(cfg, 10)
    bench = [rollout_states(cfg, "pick_place", "workspace", i, planner)[0].block.centre for i in range(4)]
    val = [rollout_states(cfg, "pick_place", "workspace", i, planner, validation=True)[0].block.centre
           for i in range(4)]
    again = [rollout_states(cfg, "pick_place", "workspace", i, planner, validation=True)[0].block.centre
             for i in range(4)]
    assert val == again
    assert min(np.linalg.norm(np.subtract(a, b)) for a in bench for b in val) > 1e-6
    for x, y, _ in val:                          # the same distribution: the robot workspace
        assert WORKSPACE_X[0] <= x <= WORKSPACE_X[1] and WORKSPACE_Y[0] <= y <= WORKSPACE_Y[1]
