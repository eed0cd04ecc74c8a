"""Synchronisation: bracketed interpolation, clock checks, the TF buffer, actions' rotation."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from skelpipe.camera import make_transform, rpy_to_matrix
from skelpipe.robot import sync as S
from skelpipe.robot.images import stored_frame_transform
from skelpipe.rotation6d import rotation_6d, rotation_from_6d

MS = 1_000_000


def test_interpolation_is_exact_on_linear_signals_and_drops_outside_brackets():
    t = np.array([0, 10, 20, 30, 80, 90], dtype=np.int64) * MS
    v = np.stack([t / 1e9 * 2.0 + 1.0, -t / 1e9], axis=1)
    q = np.array([-5, 0, 4, 15, 25, 50, 85, 95], dtype=np.int64) * MS
    out, ok, why = S.interpolate_bracketed(t, v, q, max_gap_ns=30 * MS)
    assert ok.tolist() == [False, True, True, True, True, False, True, False]
    assert why[0] == S.NO_JOINTS_BEFORE and why[5] == S.JOINT_GAP and why[7] == S.NO_JOINTS_AFTER
    assert np.allclose(out[ok, 0], q[ok] / 1e9 * 2.0 + 1.0, atol=1e-12)
    assert np.isnan(out[~ok]).all()


def test_nan_samples_drop_only_the_frames_they_touch():
    t = np.arange(6, dtype=np.int64) * 10 * MS
    v = np.ones((6, 1))
    v[2] = np.nan
    out, ok, why = S.interpolate_bracketed(t, v, np.array([5, 15, 25, 45]) * MS, 20 * MS)
    assert ok.tolist() == [True, False, False, True]
    assert why[1] == why[2] == S.NON_FINITE


def test_sample_buffer_out_of_order_and_trim():
    buf = S.SampleBuffer(1, keep_ns=50 * MS)
    for t in (0, 20, 10, 30, 40):
        buf.add(t * MS, np.array([float(t)]))
    assert buf.times_ns().tolist() == [0, 10 * MS, 20 * MS, 30 * MS, 40 * MS]
    out, ok, _ = buf.interpolate(np.array([15 * MS]), 20 * MS)
    assert ok[0] and np.isclose(out[0, 0], 15.0)
    assert buf.as_of(25 * MS, 10 * MS)[0] == 20.0 and buf.as_of(25 * MS, 1 * MS) is None
    for t in range(50, 400, 10):
        buf.add(t * MS, np.array([float(t)]))
    buf.trim_before(390 * MS)
    assert len(buf) <= 7  # bounded by the window, not by the stream length


def test_clock_choice():
    log = np.arange(10, dtype=np.int64) * 10 * MS + 1_700_000_000 * 10**9
    assert S.choose_clock(log - 3 * MS, log).source == "header"
    assert S.choose_clock(np.zeros(10, dtype=np.int64), log).reason.startswith("header stamps are zero")
    sim = log - log[0] + 291 * 10**9  # the PR2 bag: simulation time
    c = S.choose_clock(sim, log)
    assert c.source == "log" and "another clock" in c.reason
    assert S.choose_clock(log[::-1].copy(), log).source == "log"
    assert S.choose_clock(sim, log, mode="header").source == "header"
    assert S.nominal_period_ns(log) == 10 * MS


def test_tf_buffer_static_dynamic_and_chains():
    tf = S.TfBuffer()
    A = make_transform(rpy_to_matrix((0.1, 0.2, 0.3)), (1, 2, 3))
    tf.add("base", "camera_link", 0, A)  # zero stamp: constant
    B0 = make_transform(np.eye(3), (0, 0, 0))
    B1 = make_transform(Rotation.from_euler("z", 0.4).as_matrix(), (0.2, 0, 0))
    tf.add("camera_link", "optical", 100 * MS, B0)
    tf.add("camera_link", "optical", 200 * MS, B1)
    T = tf.lookup("base", "optical", 150 * MS)
    mid = make_transform(Rotation.from_euler("z", 0.2).as_matrix(), (0.1, 0, 0))
    assert np.allclose(T, A @ mid, atol=1e-12)
    assert tf.lookup("base", "optical", 250 * MS) is None  # no extrapolation
    assert np.allclose(tf.lookup("optical", "base", 100 * MS), np.linalg.inv(A @ B0))
    assert tf.lookup("base", "unknown", 0) is None


def test_rotation_6d_round_trip():
    R = Rotation.random(5, random_state=0).as_matrix()
    r6 = rotation_6d(R)
    assert r6.shape == (5, 6) and np.allclose(r6[:, :3], R[:, :, 0])
    assert np.allclose(rotation_from_6d(r6), R)


def test_frame_plan_crop_maps_pixels():
    plan = stored_frame_transform(640, 480, (320, 320, "crop"))
    assert plan.crop_xywh == (80, 0, 480, 480) and plan.size == (320, 320)
    img = np.zeros((480, 640, 3), np.uint8)
    img[:, 80:560] = 200
    out = plan.image(img)
    assert out.shape == (320, 320, 3) and out.min() == 200


def test_reduced_jpeg_decode_matches_full_decode_and_resize():
    import cv2

    from skelpipe.robot.bags import ImageMessage
    from skelpipe.robot.images import decode_image

    y, x = np.mgrid[0:480, 0:640]
    rgb = np.stack([x % 256, y % 256, (x + y) % 256], axis=-1).astype(np.uint8)
    rgb = cv2.GaussianBlur(rgb, (0, 0), 3)
    ok, jpg = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    msg = ImageMessage(0, True, "jpeg", jpg.tobytes())
    plan = stored_frame_transform(640, 480, (320, 240, "stretch"))
    assert plan.jpeg_reduction == 2
    small = decode_image(msg, plan.jpeg_reduction)
    assert small.shape == (240, 320, 3) and plan.accepts(small)
    reference = cv2.resize(decode_image(msg), (320, 240), interpolation=cv2.INTER_AREA)
    assert np.abs(plan.image(small).astype(int) - reference).mean() < 2.0  # grey levels
    assert not plan.accepts(np.zeros((100, 100, 3), np.uint8))
