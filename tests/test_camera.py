import json

import cv2
import numpy as np
import pytest

from skelpipe import camera as C
from skelpipe.errors import BadInput


@pytest.mark.parametrize("dist", [(), (0.1, -0.05, 0.001, 0.002), (0.12, -0.3, 0.001, -0.002, 0.1),
                                  (0.1, -0.2, 0.001, 0.002, 0.05, 0.01, -0.02, 0.03)])
def test_project_matches_opencv(dist):
    rng = np.random.default_rng(0)
    intr = C.Intrinsics(612.3, 608.9, 318.2, 241.7, 640, 480, dist)
    pts = rng.uniform([-0.3, -0.2, 0.3], [0.3, 0.2, 1.5], size=(500, 3))
    ours = intr.project(pts)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), intr.K, intr.dist_array)
    assert np.abs(ours[:, :2] - ref[:, 0]).max() < 1e-6
    assert np.array_equal(ours[:, 2], pts[:, 2])           # metric depth kept
    back = intr.unproject(ours[:, :2], ours[:, 2])
    assert np.abs(back - pts).max() < 1e-6


def test_uvd_normalised_and_behind_camera_is_nan():
    intr = C.Intrinsics(500, 500, 319.5, 239.5, 640, 480)
    uvd = intr.project_uvd(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    assert np.allclose(uvd[0], [319.5 / 640, 239.5 / 480, 1.0])
    assert np.isnan(uvd[1, :2]).all()


def test_resize_and_crop_keep_points_on_their_pixels():
    intr = C.Intrinsics(500, 500, 320.0, 240.0, 640, 480, (0.05, -0.01, 0, 0, 0))
    pts = np.array([[0.1, -0.05, 0.8], [-0.2, 0.1, 1.2]])
    px = intr.project(pts)[:, :2]
    half = intr.resized(320, 240).project(pts)[:, :2]
    assert np.allclose(half, (px + 0.5) * 0.5 - 0.5)
    crop = intr.cropped(80, 0, 480, 480).project(pts)[:, :2]
    assert np.allclose(crop, px - [80, 0])


def test_camera_info_ros1_and_ros2():
    K = [500.0, 0, 320, 0, 501, 240, 0, 0, 1]
    ros2 = {"k": K, "d": [0.1, 0.01, 0, 0, 0.001], "width": 640, "height": 480, "distortion_model": "plumb_bob"}
    ros1 = {"K": K, "D": [0.1, 0.01, 0, 0, 0.001], "width": 640, "height": 480, "distortion_model": "plumb_bob"}
    a, b = C.intrinsics_from_camera_info(ros2), C.intrinsics_from_camera_info(ros1)
    assert a == b and a.fy == 501 and a.dist == (0.1, 0.01, 0, 0, 0.001)
    with pytest.raises(ValueError):
        C.intrinsics_from_camera_info(ros2 | {"k": [0.0] * 9})


def test_calibration_files(tmp_path):
    ros_yaml = tmp_path / "cam.yaml"
    ros_yaml.write_text("image_width: 640\nimage_height: 480\ncamera_name: cam\n"
                        "camera_matrix: {rows: 3, cols: 3, data: [500, 0, 320, 0, 500, 240, 0, 0, 1]}\n"
                        "distortion_model: plumb_bob\n"
                        "distortion_coefficients: {rows: 1, cols: 5, data: [0.1, 0, 0, 0, 0]}\n")
    assert C.load_intrinsics(ros_yaml).dist == (0.1, 0.0, 0.0, 0.0, 0.0)
    fs_path = tmp_path / "cv.yaml"
    fs = cv2.FileStorage(str(fs_path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    fs.write("camera_matrix", np.array([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.array([[0.01, 0.02, 0.0, 0.0, 0.0]]))
    fs.release()
    cv = C.load_intrinsics(fs_path)
    assert (cv.fx, cv.width, cv.height) == (900, 1280, 720)
    js = tmp_path / "cam.json"
    js.write_text(json.dumps({"fx": 400, "fy": 401, "cx": 160, "cy": 120, "width": 320, "height": 240}))
    assert C.load_intrinsics(js).fy == 401
    bad = tmp_path / "bad.yaml"
    bad.write_text("just: words\n")
    with pytest.raises(BadInput, match="bad.yaml"):
        C.load_intrinsics(bad)
    with pytest.raises(BadInput, match="not found"):
        C.load_intrinsics(tmp_path / "missing.yaml")


def test_transforms():
    R = C.rpy_to_matrix((0.3, -0.2, 1.1))
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1)
    T = C.make_transform(R, (0.1, 0.2, 0.3))
    p = np.array([[0.5, -0.1, 0.2]])
    assert np.allclose(C.transform_points(C.invert_transform(T), C.transform_points(T, p)), p)
    # quaternion of a 90 degree yaw
    assert np.allclose(C.quat_to_matrix((0, 0, np.sqrt(0.5), np.sqrt(0.5))), C.rpy_to_matrix((0, 0, np.pi / 2)))
    T_world_cam = C.look_at((1.0, 0, 0.5), (0, 0, 0.5))
    target_in_cam = C.transform_points(C.invert_transform(T_world_cam), [[0, 0, 0.5]])
    assert np.allclose(target_in_cam, [[0, 0, 1.0]])       # optical axis points at the target
