"""A held block stays held while the hand squeezes (tips inside it may cross its centre) and is
dropped when the hand opens: the hold test of ``sim.step`` (found by closed-loop learned rollouts,
whose closure overshoots the demos' by a few percent)."""

from __future__ import annotations

import numpy as np

from skelpipe.bench import sim
from skelpipe.bench.hands import INDEX_TIP, MIDDLE_TIP, THUMB_TIP
from skelpipe.bench.world import episode_rng, sample_scene


def tips(centre, thumb_dy: float, fingers_dy: float) -> np.ndarray:
    kp = np.tile(np.asarray(centre) + [0, 0, 0.12], (21, 1))
    kp[THUMB_TIP] = np.asarray(centre) + [0, thumb_dy, 0]
    kp[INDEX_TIP] = kp[MIDDLE_TIP] = np.asarray(centre) + [0, fingers_dy, 0]
    return kp


def test_squeezing_keeps_the_block_opening_drops_it():
    scene = sample_scene("reach_grasp", "workspace", episode_rng(0, "hold"))
    block = scene.block
    c = np.array(block.centre)
    hand = np.eye(4)
    hand[:3, 3] = c + [0, 0, 0.12]
    state = sim.SimState(hand, np.zeros(1), 0.0, tips(c, -0.05, 0.05), block)
    state = sim.step(state, scene, hand, np.zeros(1), 0.8, tips(c, -0.026, 0.026))
    assert state.held
    crossed = tips(c, 0.004, 0.008)               # both tips inside, past the centre: not opposed
    assert sim.closing_grasp(crossed, 0.95, block) is None   # never a new grasp
    state = sim.step(state, scene, hand, np.zeros(1), 0.95, crossed)
    assert state.held                              # but a held block is not dropped by squeezing
    state = sim.step(state, scene, hand, np.zeros(1), 0.1, tips(c, -0.03, 0.03))
    assert not state.held                          # opening releases it
