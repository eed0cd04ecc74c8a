"""Pixel-level properties of draw_overlay on synthetic skeletons and frames."""

from __future__ import annotations

import math

import numpy as np
import pytest
from synthetic_hands import flat_hand, project_hands, textured_frame, two_hands

from skelpipe.camera import Intrinsics
from skelpipe.keypoints import canonicalise, empty
from skelpipe.overlay import STYLES, FrameTransform, OverlayStyle, clip_segments, draw_overlay, plan_overlay
from skelpipe.skeleton import BONES, FINGERTIPS, WRIST, keypoint_colour

SIZE = 384
BACKGROUND = (40, 40, 40)
INTR = Intrinsics.from_fov(SIZE, SIZE, 60.0)  # f ~ 332 px


def grey(width: int = SIZE, height: int = SIZE) -> np.ndarray:
    return np.full((height, width, 3), BACKGROUND, dtype=np.uint8)


def pixel(image: np.ndarray, x: float, y: float) -> np.ndarray:
    return image[int(round(y)), int(round(x))].astype(int)


def single_point(hand: int, kp: int, u: float, v: float, d: float) -> np.ndarray:
    keypoints = empty(1)[0]
    keypoints[hand, kp] = (u, v, d, 1.0)
    return keypoints


def colour_mask(image: np.ndarray, colour: tuple[int, int, int], tol: int = 0) -> np.ndarray:
    return (np.abs(image.astype(int) - np.array(colour)) <= tol).all(axis=-1)


def test_wrist_and_fingertips_have_their_colour_on_a_textured_frame():
    hands = np.stack([flat_hand((-0.09, 0.08, 0.5), mirror=True, tilt_depth_m=0.4),
                      flat_hand((0.09, 0.08, 0.55), tilt_depth_m=-0.3)])
    keypoints = project_hands(hands, INTR)
    frame = textured_frame(SIZE, SIZE)
    out = draw_overlay(frame, keypoints, INTR)
    for hand in range(2):
        for kp in (WRIST,) + FINGERTIPS:
            u, v = keypoints[hand, kp, :2]
            assert 0 < u < 1 and 0 < v < 1
            assert np.array_equal(pixel(out, u * SIZE, v * SIZE), keypoint_colour(hand, kp)), (hand, kp)
    assert not np.array_equal(out, frame)


def test_marker_centre_lands_on_uv_through_a_resize_transform():
    stored = Intrinsics(600.0, 590.0, 321.3, 238.7, 640, 480)
    transform = FrameTransform.create("resize", 640, 480, SIZE, SIZE)
    u, v, d = 0.4137, 0.6021, 0.6
    stored_kp = single_point(1, 8, u, v, d)
    out_kp = transform.keypoints(stored_kp)
    out_intr = transform.intrinsics(stored)
    bg = grey()
    out = draw_overlay(bg, out_kp, out_intr)
    colour = np.array(keypoint_colour(1, 8), dtype=float)
    # coverage per pixel (0..1) from the anti-aliased blend with the background
    alpha = ((out.astype(float) - bg) / (colour - np.array(BACKGROUND))).mean(axis=-1).clip(0, 1)
    ys, xs = np.mgrid[0:SIZE, 0:SIZE]
    centroid = np.array([(alpha * xs).sum(), (alpha * ys).sum()]) / alpha.sum()
    expected = transform.pixels(np.array([u * 640, v * 480]))
    assert np.allclose(centroid, expected, atol=0.25), (centroid, expected)
    # and the marker has the depth-adaptive radius f * r / d (plus OpenCV's ~0.5 px soft edge)
    radius = math.sqrt(out_intr.fx * out_intr.fy) * OverlayStyle().joint_radius_m / d
    assert math.pi * radius ** 2 < alpha.sum() < math.pi * (radius + 1.0) ** 2


def test_near_point_gets_a_larger_marker_than_the_same_point_farther_away():
    colour = keypoint_colour(0, 12)
    areas = {}
    for d in (0.3, 0.6, 1.2):
        out = draw_overlay(grey(), single_point(0, 12, 0.5, 0.5, d), INTR)
        areas[d] = int(colour_mask(out, colour, tol=2).sum())
    assert areas[0.3] > areas[0.6] > areas[1.2] > 0
    # radius ~ 1 / d: doubling the distance quarters the area (within the clamps here)
    assert areas[0.3] / areas[0.6] == pytest.approx(4.0, rel=0.35)


def test_marker_size_is_clamped():
    style = OverlayStyle()
    colour = keypoint_colour(1, 0)
    near = colour_mask(draw_overlay(grey(), single_point(1, 0, 0.5, 0.5, 0.01), INTR), colour, 2).sum()
    far = colour_mask(draw_overlay(grey(), single_point(1, 0, 0.5, 0.5, 50.0), INTR), colour, 2).sum()
    assert math.pi * (style.max_joint_radius_px - 1) ** 2 < near < math.pi * (style.max_joint_radius_px + 1) ** 2
    assert 1 <= far <= math.pi * (style.min_joint_radius_px + 1) ** 2


def crossing_bones(left_depth: float, right_depth: float) -> np.ndarray:
    """Left index MCP->PIP horizontal, right middle MCP->PIP vertical, crossing at the centre."""
    keypoints = empty(1)[0]
    keypoints[0, 5] = (0.15, 0.5, left_depth, 1)
    keypoints[0, 6] = (0.85, 0.5, left_depth, 1)
    keypoints[1, 9] = (0.5, 0.15, right_depth, 1)
    keypoints[1, 10] = (0.5, 0.85, right_depth, 1)
    return keypoints


def test_near_bone_is_on_top_where_it_crosses_a_far_one():
    centre = SIZE * 0.5
    out = draw_overlay(grey(), crossing_bones(0.4, 0.8), INTR)
    assert np.array_equal(pixel(out, centre, centre), keypoint_colour(0, 6))
    out = draw_overlay(grey(), crossing_bones(0.8, 0.4), INTR)
    assert np.array_equal(pixel(out, centre, centre), keypoint_colour(1, 10))
    # both bones are drawn away from the crossing
    assert np.array_equal(pixel(out, SIZE * 0.3, centre), keypoint_colour(0, 6))
    assert np.array_equal(pixel(out, centre, SIZE * 0.3), keypoint_colour(1, 10))


def test_near_joint_covers_far_bone_and_far_joint_is_under_near_bone():
    keypoints = crossing_bones(0.8, 0.4)
    keypoints[0, 0] = (0.5, 0.5, 0.3, 1)  # left wrist, nearest of all, at the crossing
    out = draw_overlay(grey(), keypoints, INTR)
    assert np.array_equal(pixel(out, SIZE * 0.5, SIZE * 0.5), keypoint_colour(0, 0))
    keypoints[0, 0] = (0.5, 0.5, 2.0, 1)  # now far behind both bones
    out = draw_overlay(grey(), keypoints, INTR)
    assert np.array_equal(pixel(out, SIZE * 0.5, SIZE * 0.5), keypoint_colour(1, 10))


def test_out_of_frame_joint_is_not_drawn_and_its_bone_is_clipped_at_the_border():
    keypoints = empty(1)[0]
    keypoints[1, 0] = (0.5, 0.5, 0.2, 1)  # wrist, in frame
    keypoints[1, 5] = ((SIZE + 2.0) / SIZE, 0.5, 0.2, 1)  # index MCP 2 px right of the frame
    style = OverlayStyle()
    plan = plan_overlay(keypoints, INTR, style)
    assert [(k, h, i) for k, h, i in zip(plan.kind, plan.hand, plan.index)] == [(0, 1, 4), (1, 1, 0)]
    out = draw_overlay(grey(), keypoints, INTR, style)
    colour = keypoint_colour(1, 5)
    y = SIZE // 2
    assert np.array_equal(pixel(out, SIZE - 1, y), colour)  # the bone reaches the border
    # a max-radius marker centred 2 px outside would colour these border pixels; none is there
    half_width = style.max_bone_width_px / 2
    for dy in range(int(half_width) + 2, int(style.max_joint_radius_px) - 1):
        for x in (SIZE - 1, SIZE - 3):
            assert np.array_equal(pixel(out, x, y + dy), BACKGROUND), dy
            assert np.array_equal(pixel(out, x, y - dy), BACKGROUND), dy


def test_far_out_of_frame_point_from_tiny_depth_does_not_break_clipping():
    keypoints = empty(1)[0]
    keypoints[0, 0] = (0.5, 0.5, 0.5, 1)
    keypoints[0, 5] = (4.0e7, 0.5, 1e-6, 1)  # projection blew up near the camera plane
    out = draw_overlay(grey(), keypoints, INTR)
    assert np.array_equal(pixel(out, SIZE - 1, SIZE // 2), keypoint_colour(0, 5))


def test_invalid_points_and_their_bones_are_not_drawn():
    keypoints = two_hands(INTR)
    full = draw_overlay(grey(), keypoints, INTR)
    tip, dip = keypoints[1, 8, :2] * SIZE, keypoints[1, 7, :2] * SIZE
    assert np.array_equal(pixel(full, *tip), keypoint_colour(1, 8))
    keypoints[1, 8, 3] = 0.0
    keypoints = canonicalise(keypoints)  # invalid -> (0, 0, 0, 0)
    out = draw_overlay(grey(), keypoints, INTR)
    assert np.array_equal(pixel(out, *tip), BACKGROUND)
    assert np.array_equal(pixel(out, *(0.5 * (tip + dip))), BACKGROUND)  # the DIP->tip bone
    assert np.array_equal(pixel(out, 0, 0), BACKGROUND)  # the canonical zeros are not drawn
    changed = (out != full).any(axis=-1)
    ys, xs = np.nonzero(changed)
    assert np.hypot(xs - tip[0], ys - tip[1]).max() <= np.hypot(*(tip - dip)) + 12


def test_all_invalid_leaves_the_frame_unchanged_and_input_is_never_modified():
    frame = textured_frame(SIZE, SIZE, seed=3)
    before = frame.copy()
    assert np.array_equal(draw_overlay(frame, empty(1)[0], INTR), frame)
    draw_overlay(frame, two_hands(INTR), INTR)
    assert np.array_equal(frame, before)


def test_draw_order_is_far_to_near_with_joints_above_their_own_bones():
    keypoints = project_hands(np.stack([flat_hand((-0.09, 0.08, 0.5), True, 0.8),
                                        flat_hand((0.09, 0.08, 0.45), False, -0.5)]), INTR)
    plan = plan_overlay(keypoints, INTR)
    assert np.all(np.diff(plan.depth_key) <= 0)
    position = {(int(k), int(h), int(i)): n for n, (k, h, i) in enumerate(zip(plan.kind, plan.hand, plan.index))}
    for hand in range(2):
        for b, (p, c) in enumerate(BONES):
            assert position[(0, hand, b)] < position[(1, hand, p)]
            assert position[(0, hand, b)] < position[(1, hand, c)]


def test_style_presets_and_bad_arguments():
    assert OverlayStyle.named("default") == OverlayStyle()
    assert set(STYLES) >= {"default", "thin", "bold", "joints"}
    with pytest.raises(KeyError, match="known"):
        OverlayStyle.named("neon")
    with pytest.raises(ValueError):
        OverlayStyle(min_joint_radius_px=5, max_joint_radius_px=2)
    with pytest.raises(ValueError, match="intrinsics"):
        draw_overlay(grey(200, 100), empty(1)[0], INTR)
    with pytest.raises(ValueError):
        draw_overlay(np.zeros((SIZE, SIZE), np.uint8), empty(1)[0], INTR)
    out = draw_overlay(grey(), two_hands(INTR), INTR, STYLES["joints"])
    thumb_cmc, wrist = two_hands(INTR)[0, [1, 0], :2] * SIZE
    assert np.array_equal(pixel(out, *(0.5 * (thumb_cmc + wrist))), BACKGROUND)  # no bones


def column_thickness(image: np.ndarray, colour: tuple[int, int, int], x: float) -> int:
    return int(colour_mask(image[:, int(round(x))], colour, tol=2).sum())


def test_bone_width_follows_depth_along_the_bone():
    colour = keypoint_colour(0, 6)

    def bone(d_mcp: float, d_pip: float) -> np.ndarray:
        keypoints = empty(1)[0]
        keypoints[0, 5] = (0.1, 0.5, d_mcp, 1)
        keypoints[0, 6] = (0.9, 0.5, d_pip, 1)
        return keypoints

    near = draw_overlay(grey(), bone(0.3, 0.3), INTR)
    far = draw_overlay(grey(), bone(0.9, 0.9), INTR)
    assert column_thickness(near, colour, SIZE * 0.5) > column_thickness(far, colour, SIZE * 0.5) >= 1
    tapered = draw_overlay(grey(), bone(0.3, 1.2), INTR)
    assert column_thickness(tapered, colour, SIZE * 0.25) > column_thickness(tapered, colour, SIZE * 0.75)


def test_clip_segments_keeps_the_part_inside_the_border():
    start = np.array([[10.0, 10.0], [10.0, 10.0], [-50.0, -50.0], [5.0, -20.0]])
    end = np.array([[30.0, 10.0], [110.0, 10.0], [-10.0, -60.0], [5.0, 200.0]])
    t0, t1, kept = clip_segments(start, end, 100, 50)
    assert kept.tolist() == [True, True, False, True]
    assert (t0[0], t1[0]) == (0.0, 1.0)
    assert 10 + 100 * t1[1] == pytest.approx(99.5)  # right border at x = W - 0.5
    assert -20 + 220 * t0[3] == pytest.approx(-0.5) and -20 + 220 * t1[3] == pytest.approx(49.5)
