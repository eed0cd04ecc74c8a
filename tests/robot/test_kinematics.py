"""Batched FK (pytorch-kinematics, mimic expansion, mount composition) against yourdfpy, and FK of
the real recordings."""

from __future__ import annotations

import numpy as np
import pytest
from robot_helpers import SHARED_DATA, load_urdf, reference_keypoints_base

from skelpipe.robot.bags import JointState, open_bag
from skelpipe.robot.embodiment import load_embodiment
from skelpipe.robot.kinematics import KinematicChain
from skelpipe.robot.rig import RigModel
from skelpipe.robot.synth import _limits


@pytest.fixture
def shared(monkeypatch):
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    monkeypatch.setenv("SKELPIPE_URDF_PATH", str(SHARED_DATA / "urdf"))
    return SHARED_DATA


@pytest.mark.parametrize("name", ["fr3_xhand", "fr3_inspire", "fr3_allegro", "fr3_shadow"])
def test_rig_keypoints_match_yourdfpy(shared, name):
    emb = load_embodiment(name)
    rig = RigModel(emb)
    limits = _limits(emb)
    rng = np.random.default_rng(0)
    names = emb.recorded_joint_names()
    q = np.array([[rng.uniform(*limits[n]) for n in names] for _ in range(4)])
    got = rig.forward(q).keypoints_base
    for b in range(len(q)):
        ref = reference_keypoints_base(emb, dict(zip(names, q[b])))
        assert np.array_equal(np.isnan(ref), np.isnan(got[b]))
        assert np.nanmax(np.abs(ref - got[b])) < 1e-6  # metres


def test_fr3_json_mcap_home_pose_flange(shared):
    path = shared / "bags" / "franka_fr3_json_mcap" / "trajectory_20250527_003442_00m02s.mcap"
    with open_bag(path) as bag:
        assert bag.backend == "mcap+json"
        js = next(m.msg for m in bag.messages(["/joint_states"]) if isinstance(m.msg, JointState))
    chain = KinematicChain(shared / "urdf" / "franka_fr3" / "fr3.urdf", ["fr3_link8"])
    q = np.array([[js.position[js.names.index(j)] for j in chain.joint_names]])
    assert np.allclose(q[0], [0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    T = chain.forward(q)["fr3_link8"][0]
    assert np.allclose(T[:3, 3], [0.307, 0.0, 0.590], atol=1e-3)


def test_pr2_bag_joint_states_fk(shared):
    """The real PR2 ROS 1 bag through the fallback reader; FK of its joint states with its URDF
    (which has <transmission> tags pytorch-kinematics rejects unless stripped) equals yourdfpy."""
    d = shared / "bags" / "ros1_pr2_joint_states"
    with open_bag(d / "joint_states_indexed.bag") as bag:
        assert bag.backend == "rosbag1+noetic"
        msgs = []
        for m in bag.messages(["joint_states"]):
            msgs.append(m.msg)
            if len(msgs) == 400:
                break
    assert len(msgs[0].names) == 42
    links = ["r_gripper_palm_link", "l_gripper_palm_link", "head_plate_frame"]
    chain = KinematicChain(d / "pr2.urdf", links)
    ref = load_urdf(str(d / "pr2.urdf"))
    for js in (msgs[0], msgs[-1]):
        byname = dict(zip(js.names, js.position))
        q = np.array([[byname.get(j, 0.0) for j in chain.joint_names]])
        got = chain.forward(q)
        ref.update_cfg({j: byname.get(j, 0.0) for j in ref.actuated_joint_names})
        for link in links:
            assert np.allclose(got[link][0], ref.get_transform(link, ref.base_link), atol=1e-6)
