"""The world: rig files, seeded scenes, deterministic rendering with the hands visible."""

from __future__ import annotations

import numpy as np
import pytest

from skelpipe.bench.episode import human_frames, robot_frames
from skelpipe.bench.human_demo import plan_human_demo
from skelpipe.bench.render import render_scene
from skelpipe.bench.robot_demo import plan_robot_demo
from skelpipe.bench.world import VARIATIONS, episode_rng, load_rig, sample_scene, save_rig
from skelpipe.errors import BadConfig, BadInput


def test_rig_file_round_trip_and_errors(tmp_path, rig):
    path = save_rig(rig, tmp_path / "rig.yaml")
    back = load_rig(path)
    assert back.intrinsics == rig.intrinsics
    np.testing.assert_allclose(back.T_base_camera, rig.T_base_camera, atol=1e-8)
    (tmp_path / "bad.yaml").write_text("image_width: 640\n")
    with pytest.raises(BadConfig, match="intrinsics"):
        load_rig(tmp_path / "bad.yaml")
    with pytest.raises(BadInput, match="not found"):
        load_rig(tmp_path / "missing.yaml")
    (tmp_path / "look.yaml").write_text("image_width: 320\nimage_height: 240\nintrinsics: {fx: 300, fy: 300, cx: 160, cy: 120}\n"
                                        "look_at: {eye: [1.5, -0.3, 1.0], target: [0.5, -0.3, 0.0]}\n")
    assert load_rig(tmp_path / "look.yaml").intrinsics.width == 320


def test_world_seed_fixes_every_choice():
    a = sample_scene("pick_place", "rotated", episode_rng(7, "robot-scene", "k"))
    b = sample_scene("pick_place", "rotated", episode_rng(7, "robot-scene", "k"))
    c = sample_scene("pick_place", "rotated", episode_rng(8, "robot-scene", "k"))
    assert a == b and a != c
    assert 30 <= abs(np.degrees(a.block.yaw)) <= 60


def test_variations_place_the_objects():
    ys = {v: sample_scene("pick_place", v, episode_rng(0, v)).block.centre[1] for v in ("left", "centre", "right")}
    assert ys["left"] > ys["centre"] + 0.1 > ys["right"] + 0.2
    moved = sample_scene("pick_place", "pad_moved", episode_rng(0, "x")).pad.centre
    default = sample_scene("pick_place", "centre", episode_rng(0, "x")).pad.centre
    assert np.hypot(moved[0] - default[0], moved[1] - default[1]) > 0.15
    assert len(sample_scene("reach_grasp", "distractor", episode_rng(0, "d")).distractors) == 1
    assert set(VARIATIONS) >= {"left", "centre", "right", "rotated", "pad_moved", "distractor"}


def test_identical_states_render_identical_frames(rig):
    scene = sample_scene("pick_place", "distractor", episode_rng(0, "r"))
    a = render_scene(rig, scene, scene.block)
    b = render_scene(rig, scene, scene.block)
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    other = sample_scene("pick_place", "distractor", episode_rng(1, "r"))
    assert not np.array_equal(a, render_scene(rig, other, other.block))


def _visible(rig, scene, frame) -> float:
    """Fraction of pixels that differ from the empty scene."""
    empty = render_scene(rig, scene, scene.block)
    return float((np.abs(frame.astype(int) - empty).sum(-1) > 30).mean())


def test_robot_and_human_hands_are_drawn(rig, robot, robot_planner, human_planner):
    scene = sample_scene("reach_grasp", "centre", episode_rng(0, "v"))
    demo = plan_robot_demo(robot, robot_planner, scene, episode_rng(0, "s"))
    frame = next(robot_frames(rig, robot, demo.trace, demo.rows))
    assert _visible(rig, scene, frame) > 0.05  # arms and hand
    trace = plan_human_demo(human_planner, scene, episode_rng(0, "h"))
    frame = next(human_frames(rig, trace, 0.18))
    skin = (np.abs(frame.astype(int) - (224, 172, 140)) < 40).all(-1)
    assert skin.sum() > 400 and _visible(rig, scene, frame) > 0.005
    # the block is grasped in the middle of the demo, so it is drawn in the hand, lifted
    lifted = np.flatnonzero(trace.held)[-1]
    assert trace.blocks[lifted].centre[2] > scene.block.centre[2] + 0.05
