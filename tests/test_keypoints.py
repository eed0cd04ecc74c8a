import numpy as np

from skelpipe import keypoints as K
from skelpipe.dataset.stats import KeypointStats


def random_keypoints(rng, T=7):
    kp = np.zeros((T, 2, 21, 4), np.float32)
    kp[..., 0] = rng.uniform(-0.2, 1.2, (T, 2, 21))     # out-of-frame values kept
    kp[..., 1] = rng.uniform(-0.2, 1.2, (T, 2, 21))
    kp[..., 2] = rng.uniform(0.2, 1.5, (T, 2, 21))
    kp[..., 3] = rng.random((T, 2, 21)) > 0.3
    return K.canonicalise(kp)


def test_layout_and_names():
    assert K.FLAT_SIZE == 168
    names = K.flat_names()
    assert names[:4] == ["left.wrist.u", "left.wrist.v", "left.wrist.d", "left.wrist.valid"]
    assert names[-1] == "right.little_tip.valid"
    kp = random_keypoints(np.random.default_rng(0))
    assert np.array_equal(K.from_flat(K.to_flat(kp)), kp)
    # flattening order is (hand, keypoint, channel)
    assert K.to_flat(kp)[0, 21 * 4 + 2] == kp[0, 1, 0, 2]


def test_depth_not_positive_is_invalid_and_zeroed():
    uvd = np.array([[0.5, 0.5, 0.7], [0.5, 0.5, 0.0], [0.5, 0.5, -1.0], [np.nan, 0.1, 1.0]])
    out = K.from_uvd(uvd, np.ones(4, bool))
    assert out[:, 3].tolist() == [1, 0, 0, 0]
    assert (out[1:] == 0).all()


def test_normalisation_round_trip_and_encoding():
    rng = np.random.default_rng(1)
    kp = random_keypoints(rng)
    stats = KeypointStats.from_points(K.valid_points(kp))
    x = K.normalise(kp, stats)
    valid = kp[..., 3] > 0.5
    assert set(np.unique(x[..., 3])) <= {-0.5, 0.5}
    assert (x[..., 3][valid] == 0.5).all() and (x[..., 3][~valid] == -0.5).all()
    assert (x[~valid][:, :3] == 0).all()                     # zero-filled after normalisation
    pts = x[valid][:, :3]
    assert np.allclose(pts.mean(0), 0, atol=1e-5) and np.allclose(pts.std(0), 1, atol=1e-4)
    assert np.allclose(K.denormalise(x, stats), kp, atol=1e-6)
    assert np.array_equal(K.denormalise(x, stats)[..., 3], kp[..., 3])


def test_no_clipping_of_out_of_frame_points():
    kp = np.zeros((1, 2, 21, 4), np.float32)
    kp[..., 0], kp[..., 1], kp[..., 2], kp[..., 3] = 1.7, -0.4, 0.5, 1
    stats = KeypointStats((0.5, 0.5, 0.5), (0.25, 0.25, 0.1))
    x = K.normalise(kp, stats)
    assert np.allclose(x[..., 0], 4.8) and np.allclose(x[..., 1], -3.6)
    assert np.allclose(K.denormalise(x, stats), kp)


def test_stats_combine_is_exact():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(100, 3)), rng.normal(3, 2, size=(50, 3))
    pooled = KeypointStats.combine([KeypointStats.from_points(a), KeypointStats.from_points(b)])
    ref = KeypointStats.from_points(np.concatenate([a, b]))
    assert pooled.count == 150
    assert np.allclose(pooled.mean, ref.mean) and np.allclose(pooled.std, ref.std)
