"""Grasp, support and success predicates on constructed states."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from skelpipe.bench import sim
from skelpipe.bench.hands import INDEX_TIP, MIDDLE_TIP, THUMB_TIP, HumanHand, aperture
from skelpipe.bench.world import Box, episode_rng, sample_scene

BLOCK = Box((0.5, -0.35, 0.0225), 0.0, (0.045, 0.045, 0.045), (200, 40, 35))


def pinch(centre, half_gap: float, axis=(0.0, 1.0, 0.0)) -> np.ndarray:
    """(21, 3) keypoints with the thumb tip and index/middle tips ``half_gap`` either side of ``centre``."""
    kp = np.tile(np.asarray(centre) + [0, 0, 0.12], (21, 1))  # the rest of the hand above the block
    a = np.asarray(axis)
    kp[THUMB_TIP] = np.asarray(centre) - half_gap * a
    kp[INDEX_TIP] = kp[MIDDLE_TIP] = np.asarray(centre) + half_gap * a
    return kp


def test_a_closing_hand_around_the_block_grasps_it():
    c = np.array(BLOCK.centre)
    assert sim.closing_grasp(pinch(c, 0.0225 + 0.005), 0.8, BLOCK) == BLOCK   # 5 mm off each face, centred
    assert sim.closing_grasp(pinch(c, 0.015), 0.8, BLOCK) is not None          # squeezed in
    assert sim.closing_grasp(pinch(c, 0.0225 + 0.02), 0.8, BLOCK) is None      # gap still 2 cm too wide
    assert sim.closing_grasp(pinch(c, 0.0225 + 0.005), 0.1, BLOCK) is None     # hand not closing
    # both tips on the same side of the block are not a grasp
    same = pinch(c, 0.0225 + 0.005)
    same[THUMB_TIP] = same[INDEX_TIP] + [0, 0, 0.001]
    assert sim.closing_grasp(same, 0.8, BLOCK) is None
    # the line between the tips must pass within the tolerance of the block
    assert sim.closing_grasp(pinch(c + [0, 0, 0.0225 + 0.02], 0.03), 0.8, BLOCK) is None   # 2 cm above it
    assert sim.closing_grasp(pinch(c + [0.04, 0, 0], 0.03), 0.8, BLOCK) is None            # 1.75 cm beside it
    # a rotated block: the gap is measured along the tips' axis
    rot = replace(BLOCK, yaw=np.radians(40))
    axis = (-np.sin(rot.yaw), np.cos(rot.yaw), 0.0)
    assert sim.closing_grasp(pinch(c, 0.0275, axis), 0.8, rot) is not None
    assert sim.extent_along(rot, np.array([0.0, 1.0, 0.0])) > 0.045 * 1.3   # diagonal-ish: wider along y


def test_closing_fingers_centre_the_block_between_them():
    c = np.array(BLOCK.centre)
    off = pinch(c + [0, 0.015, 0], 0.03)          # the hand 1.5 cm off along its opposition axis
    moved = sim.closing_grasp(off, 0.8, BLOCK)
    np.testing.assert_allclose(moved.centre, c + [0, 0.015, 0], atol=1e-12)   # slid to the gap's middle
    assert moved.centre[2] == BLOCK.centre[2]                                # on its support
    assert sim.closing_grasp(pinch(c + [0, 0.04, 0], 0.03), 0.8, BLOCK) is None   # block outside the gap


def test_box_distance_is_zero_inside_and_euclidean_outside():
    c = np.array(BLOCK.centre)
    d = sim.box_distance(np.stack([c, c + [0.0225 + 0.01, 0, 0], c + [0.0325, 0.0325, 0]]), BLOCK)
    np.testing.assert_allclose(d, [0.0, 0.01, np.hypot(0.01, 0.01)], atol=1e-12)


def test_grasp_attaches_lift_carries_and_opening_drops_onto_the_pad():
    scene = sample_scene("pick_place", "workspace", episode_rng(0, "p"))
    block = scene.block
    c = np.array(block.centre)
    axis = (-np.sin(block.yaw), np.cos(block.yaw), 0.0)
    hand = np.eye(4)
    hand[:3, 3] = c + [0, 0, 0.12]
    state = sim.SimState(hand, np.zeros(1), 0.0, pinch(c, 0.05, axis), block)
    state = sim.step(state, scene, hand, np.zeros(1), 0.8, pinch(c, 0.026, axis))
    assert state.held and not sim.is_success(state, scene)
    # carry over the pad, 10 cm up: block follows the hand rigidly
    target = np.array([scene.pad.centre[0], scene.pad.centre[1], 0.15])
    moved = hand.copy()
    moved[:3, 3] += target - c
    state = sim.step(state, scene, moved, np.zeros(1), 0.8, pinch(target, 0.026, axis))
    np.testing.assert_allclose(state.block.centre, target, atol=1e-9)
    assert state.held and state.was_lifted
    # open: released, dropped onto the pad top, placed
    state = sim.step(state, scene, moved, np.zeros(1), 0.0, pinch(target, 0.06, axis))
    assert not state.held
    pad_top = scene.pad.centre[2] + scene.pad.size[2] / 2
    assert state.block.centre[2] == pad_top + block.size[2] / 2
    assert sim.is_success(state, scene)
    assert sim.stages_reached(state, scene)["placed"]


def test_success_predicates_per_task():
    scene = sample_scene("pick_place", "workspace", episode_rng(0, "s"))
    reach = replace(scene, task="reach_grasp")
    lifted = replace(scene.block, centre=(scene.block.centre[0], scene.block.centre[1], 0.08))
    held = sim.SimState(np.eye(4), np.zeros(1), 0.8, pinch(lifted.centre, 0.026), lifted, held=True,
                        was_grasped=True, was_lifted=True)
    assert sim.is_success(held, reach)
    assert not sim.is_success(held, scene)  # pick_place: still held
    low = replace(held, block=scene.block)
    assert not sim.is_success(low, reach)   # held but on the table
    # released on the table, off the pad: lifted once, not placed
    dropped = replace(held, held=False, block=scene.block)
    assert not sim.is_success(dropped, scene)
    st = sim.stages_reached(dropped, scene)
    assert st == {"reached": True, "grasped": True, "lifted": True, "placed": False}
    assert sim.task_stages("reach_grasp") == ("reached", "grasped", "lifted")


def test_block_released_over_table_rests_on_table():
    scene = sample_scene("pick_place", "workspace", episode_rng(1, "t"))
    floating = replace(scene.block, centre=(0.3, -0.6, 0.2))
    assert sim.settle(floating, scene).centre[2] == scene.block.size[2] / 2
    d = scene.distractors[0]
    over = replace(scene.block, centre=(d.centre[0], d.centre[1], 0.3))
    assert sim.settle(over, scene).centre[2] == d.size[2] + scene.block.size[2] / 2  # stacked


def _carry(scene, target):
    """A state holding the scene's block, lifted, then moved so that its centre is at ``target``."""
    block = scene.block
    c = np.array(block.centre)
    axis = (-np.sin(block.yaw), np.cos(block.yaw), 0.0)
    hand = np.eye(4)
    hand[:3, 3] = c + [0, 0, 0.12]
    state = sim.step(sim.SimState(hand, np.zeros(1), 0.0, pinch(c, 0.05, axis), block), scene, hand,
                     np.zeros(1), 0.8, pinch(c, 0.026, axis))
    assert state.held
    for point in (c + [0, 0, 0.15], np.asarray(target)):          # lifted, then to the target
        moved = hand.copy()
        moved[:3, 3] += point - c
        state = sim.step(state, scene, moved, np.zeros(1), 0.8, pinch(point, 0.026, axis))
    return state, moved, axis


def test_the_pad_on_its_platform_is_the_support_and_pushing_into_it_is_a_collision():
    scene = sample_scene("pick_place", "platform", episode_rng(2, "pl"))
    (platform,) = scene.platforms
    top = platform.size[2]
    pad = scene.pad
    assert sim.support_height(np.array(pad.centre[:2]), scene) == pad.centre[2] + pad.size[2] / 2 > top
    half = scene.block.size[2] / 2
    # placed on the raised pad and released: success
    on = np.array([pad.centre[0], pad.centre[1], pad.centre[2] + pad.size[2] / 2 + half])
    state, hand, axis = _carry(scene, on + [0, 0, 0.005])
    state = sim.step(state, scene, hand, np.zeros(1), 0.0, pinch(on, 0.06, axis))
    assert not state.held and not state.collided and sim.is_success(state, scene)
    # the robot demos' place, at table height: the held block is pushed into the platform
    low = np.array([pad.centre[0], pad.centre[1], 0.004 + half])
    state, hand, axis = _carry(scene, low)
    assert state.collided and not state.held
    assert sim.on_pad(state.block, scene)            # it settled on the pad ...
    assert not sim.is_success(state, scene)          # ... but a collision never succeeds
    assert not sim.stages_reached(state, scene)["placed"]


def test_human_hand_closes_naturally():
    hand = HumanHand(0.18)
    c = np.linspace(0, 1, 11)
    ap = aperture(hand.keypoints(np.repeat(np.eye(4)[None], 11, 0), hand.closure_joints(c)))
    assert ap[0] > 0.08 and ap[-1] < 0.03 and (np.diff(ap[2:]) < 0).all()
    from skelpipe.skeleton import hand_length

    np.testing.assert_allclose(hand_length(hand.local(0.7)), 0.18, rtol=1e-9)
