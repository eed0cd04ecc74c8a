"""FrameTransform: stored frames, keypoints and intrinsics mapped consistently to the render size."""

from __future__ import annotations

import numpy as np
import pytest

from skelpipe.camera import Intrinsics
from skelpipe.keypoints import from_uvd
from skelpipe.overlay import FrameTransform

STORED = Intrinsics(612.0, 608.0, 318.4, 243.1, 640, 480, (0.08, -0.21, 0.001, -0.0007, 0.09))


def camera_points(n: int = 50, seed: int = 0) -> np.ndarray:
    """(n, 3) metres in front of the camera, some of them outside the field of view."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.3, 1.5, n)
    return np.stack([rng.uniform(-0.5, 0.5, n) * z, rng.uniform(-0.4, 0.4, n) * z, z], axis=-1)


@pytest.mark.parametrize("mode", ["resize", "centre_crop"])
def test_keypoints_follow_the_transformed_intrinsics(mode):
    transform = FrameTransform.create(mode, 640, 480, 384, 384)
    points = camera_points()
    stored_kp = from_uvd(STORED.project_uvd(points), np.ones(len(points), bool))
    mapped = transform.keypoints(stored_kp)
    direct = transform.intrinsics(STORED).project_uvd(points)
    assert np.allclose(mapped[:, :2], direct[:, :2], atol=1e-6)
    assert np.array_equal(mapped[:, 2:], stored_kp[:, 2:])  # depth and validity unchanged


def test_centre_crop_window_and_resize_identity():
    crop = FrameTransform.create("centre_crop", 640, 480, 384, 384)
    assert (crop.crop_x0, crop.crop_y0, crop.crop_width, crop.crop_height) == (80, 0, 480, 480)
    tall = FrameTransform.create("centre_crop", 620, 1080, 384, 384)
    assert (tall.crop_x0, tall.crop_y0, tall.crop_width, tall.crop_height) == (0, 230, 620, 620)
    same = FrameTransform.create("resize", 384, 384, 384, 384)
    assert same.is_identity
    kp = np.array([[0.25, 0.75, 0.5, 1.0], [0.0, 0.0, 0.0, 0.0]], np.float32)
    assert np.allclose(same.keypoints(kp), kp)
    # a point left of the crop window stays valid, now out of frame
    out = crop.keypoints(np.array([[0.05, 0.5, 0.7, 1.0]], np.float32))
    assert out[0, 0] < 0 and out[0, 3] == 1.0
    with pytest.raises(ValueError):
        FrameTransform.create("stretch", 640, 480, 384, 384)
    with pytest.raises(ValueError):
        crop.intrinsics(Intrinsics.from_fov(320, 240, 60.0))


@pytest.mark.parametrize("mode", ["resize", "centre_crop"])
def test_image_content_lands_where_the_pixel_map_says(mode):
    transform = FrameTransform.create(mode, 640, 480, 384, 384)
    image = np.zeros((480, 640, 3), np.uint8)
    # a 6x6 white block over pixels 398..403, 154..159: its centre is (400.5, 156.5)
    image[154:160, 398:404] = 255
    out = transform.image(image)
    assert out.shape == (384, 384, 3) and out.flags.c_contiguous
    weight = out[..., 0].astype(float)
    ys, xs = np.mgrid[0:384, 0:384]
    centroid = np.array([(weight * xs).sum(), (weight * ys).sum()]) / weight.sum()
    block_centre = np.array([400.5, 156.5])
    assert np.allclose(centroid, transform.pixels(block_centre), atol=0.05)


def test_json_round_trip():
    transform = FrameTransform.create("centre_crop", 1280, 720, 384, 384)
    assert FrameTransform.from_json(transform.to_json()) == transform
