import numpy as np

from skelpipe import skeleton as sk


def test_topology_is_mano_openpose_order():
    assert len(sk.KEYPOINT_NAMES) == 21 and sk.KEYPOINT_NAMES[0] == "wrist"
    assert sk.KEYPOINT_NAMES[4] == "thumb_tip" and sk.KEYPOINT_NAMES[8] == "index_tip"
    assert sk.KEYPOINT_NAMES[20] == "little_tip"
    assert len(sk.BONES) == 20
    # every finger chain hangs off the wrist and runs base -> tip
    for f in range(5):
        base = 1 + 4 * f
        assert sk.PARENTS[base] == 0
        assert [sk.PARENTS[base + i] for i in range(1, 4)] == [base, base + 1, base + 2]
        assert all(sk.FINGER_OF[base + i] == f for i in range(4))


def test_names_and_colours():
    names = sk.all_keypoint_names()
    assert names[0] == "left.wrist" and names[21 + 8] == "right.index_tip" and len(set(names)) == 42
    table = sk.colour_table()
    assert table.shape == (2, 21, 3) and table.dtype == np.uint8
    # fingers differ in colour, hands differ by tint, joints of one finger share one colour
    assert len({tuple(table[0, t]) for t in sk.FINGERTIPS}) == 5
    assert not np.array_equal(table[0], table[1])
    assert (table[0, 5:9] == table[0, 5]).all()


def test_hand_length_is_the_middle_finger_chain():
    pts = np.zeros((21, 3))
    pts[9] = [0, 0.09, 0]
    pts[10] = [0, 0.09, 0.04]   # a bent finger: length is still the sum of bones
    pts[11] = [0, 0.12, 0.04]
    pts[12] = [0, 0.14, 0.04]
    assert np.isclose(sk.hand_length(pts), 0.09 + 0.04 + 0.03 + 0.02)
