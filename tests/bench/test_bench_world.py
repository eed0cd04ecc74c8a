"""The world: rig files, seeded scenes, deterministic rendering with the hands visible."""

from __future__ import annotations

import numpy as np
import pytest

from skelpipe.bench.episode import human_frames, robot_frames
from skelpipe.bench.human_demo import plan_human_demo
from skelpipe.bench.render import render_scene
from skelpipe.bench.robot_demo import plan_robot_demo
from skelpipe.bench.world import (
    PAD_XY,
    PLATFORM_HEIGHT_M,
    VARIATIONS,
    WORKSPACE_X,
    WORKSPACE_Y,
    episode_rng,
    load_rig,
    robot_goal_scene,
    sample_scene,
    save_rig,
)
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
    a = sample_scene("pick_place", "swapped", episode_rng(7, "robot-scene", "k"))
    b = sample_scene("pick_place", "swapped", episode_rng(7, "robot-scene", "k"))
    c = sample_scene("pick_place", "swapped", episode_rng(8, "robot-scene", "k"))
    assert a == b and a != c


def _scenes(variation, n=200):
    return [sample_scene("pick_place", variation, episode_rng(0, variation, i)) for i in range(n)]


def test_the_robot_workspace_covers_every_task_level_goal():
    seen = _scenes("workspace")
    xy = np.array([s.block.centre[:2] for s in seen])
    assert (xy.min(0) >= [WORKSPACE_X[0], WORKSPACE_Y[0]]).all() and (xy.max(0) <= [WORKSPACE_X[1], WORKSPACE_Y[1]]).all()
    assert np.ptp(xy[:, 1]) > 0.2 and np.ptp(xy[:, 0]) > 0.12          # spread over the whole region
    green = np.array([s.distractors[0].centre[:2] for s in seen])
    assert (green[:, 1] < xy[:, 1] - 0.07).all()                         # the green block on the red one's right
    pads = np.array([s.pad.centre[:2] for s in seen])
    assert np.abs(pads - PAD_XY["default"]).max() <= 0.01
    # pad_moved: the pad inside the workspace, where the robot's hand grasped but never placed
    moved = _scenes("pad_moved")
    pad = np.array([s.pad.centre[:2] for s in moved])
    assert ((pad >= [WORKSPACE_X[0], WORKSPACE_Y[0]]) & (pad <= [WORKSPACE_X[1], WORKSPACE_Y[1]])).all()
    assert min(np.linalg.norm(pad - PAD_XY["default"], axis=1)) > 0.15
    for s in moved:                                                       # nothing overlaps the pad
        for box in (s.block,) + s.distractors:
            assert abs(box.centre[1] - s.pad.centre[1]) > (s.pad.size[1] + box.size[1]) / 2
    # platform: the same pad place, raised
    raised = _scenes("platform", 20)
    assert all(s.pad.centre[2] > PLATFORM_HEIGHT_M and len(s.platforms) == 1 for s in raised)
    # swapped: the green block on the red one's left
    swapped = _scenes("swapped", 50)
    assert all(s.distractors[0].centre[1] > s.block.centre[1] + 0.07 for s in swapped)
    # beyond: the block outside the workspace (the extrapolation row)
    assert all(s.block.centre[1] > WORKSPACE_Y[1] + 0.09 for s in _scenes("beyond", 50))
    assert set(VARIATIONS) == {"workspace", "pad_moved", "platform", "swapped", "beyond"}


def test_the_robot_demos_goal_scene():
    for variation, changed in (("workspace", ()), ("pad_moved", ("pad",)), ("platform", ("pad", "platforms")),
                               ("swapped", ("block",)), ("beyond", ())):
        scene = sample_scene("pick_place", variation, episode_rng(1, variation))
        goal = robot_goal_scene(scene)
        assert {f for f in ("block", "pad", "platforms") if getattr(goal, f) != getattr(scene, f)} == set(changed)
        assert np.abs(np.subtract(goal.pad.centre[:2], PAD_XY["default"])).max() <= 0.01
        assert goal.pad.centre[2] == 0.002 and not goal.platforms
    swapped = sample_scene("pick_place", "swapped", episode_rng(1, "s"))
    assert robot_goal_scene(swapped).block.centre[:2] == swapped.distractors[0].centre[:2]


def test_identical_states_render_identical_frames(rig):
    scene = sample_scene("pick_place", "platform", episode_rng(0, "r"))
    a = render_scene(rig, scene, scene.block)
    b = render_scene(rig, scene, scene.block)
    assert a.shape == (480, 480, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    other = sample_scene("pick_place", "platform", episode_rng(1, "r"))
    assert not np.array_equal(a, render_scene(rig, other, other.block))


def _visible(rig, scene, frame) -> float:
    """Fraction of pixels that differ from the empty scene."""
    empty = render_scene(rig, scene, scene.block)
    return float((np.abs(frame.astype(int) - empty).sum(-1) > 30).mean())


def test_robot_and_human_hands_are_drawn(rig, robot, robot_planner, human_planner):
    scene = sample_scene("reach_grasp", "workspace", episode_rng(0, "v"))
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
