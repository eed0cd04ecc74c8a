"""Reading the real recordings in ../shared/data/bags and the synthetic writers' output."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from robot_helpers import SHARED_DATA

from skelpipe.errors import BadInput
from skelpipe.robot.bags import CameraInfo, ImageMessage, JointState, TfMessage, open_bag
from skelpipe.robot.images import decode_image
from skelpipe.robot.synth import SynthSpec, write_synthetic_bag


@pytest.fixture(scope="module")
def bags() -> Path:
    if not (SHARED_DATA / "bags").is_dir():
        pytest.skip("../shared/data is not present")
    return SHARED_DATA / "bags"


def test_pr2_ros1_bag_falls_back_and_streams(bags):
    with open_bag(bags / "ros1_pr2_joint_states" / "joint_states_indexed.bag") as bag:
        assert bag.backend == "rosbag1+noetic"  # AnyReader rejects its roslib/Header definition
        n, last_log, stamps = 0, 0, []
        for m in bag.messages(["joint_states"]):
            assert m.log_ns >= last_log  # log-time order
            last_log = m.log_ns
            n += 1
            if len(stamps) < 50:
                stamps.append(m.msg.stamp_ns)
        assert n == 1598
    assert np.allclose(np.diff(stamps), 10_000_000)  # 100 Hz header stamps (simulation time)
    assert 291.5e9 < stamps[0] < 291.6e9


@pytest.mark.parametrize("folder", ["ros2_all_types_mcap", "ros2_all_types_sqlite3",
                                    "ros2_all_types_mcap/test_bag_mcap.mcap"])
def test_rosbag2_all_types_both_storages(bags, folder):
    with open_bag(bags / folder) as bag:
        assert len(bag.topics) == 94
        kinds = Counter()
        images = []
        for m in bag.messages():
            kinds[type(m.msg).__name__] += 1
            if isinstance(m.msg, ImageMessage):
                images.append(m.msg)
            if isinstance(m.msg, CameraInfo):
                K = m.msg.intrinsics.K
                assert np.allclose(K, [[525, 0, 320], [0, 525, 240], [0, 0, 1]])
            if isinstance(m.msg, JointState):
                assert m.msg.names == ["joint1", "joint2", "joint3"]
            if isinstance(m.msg, TfMessage):
                parent, child, _, T = m.msg.transforms[0]
                assert (parent, child) == ("test_frame", "child_frame") and np.allclose(T[:3, 3], [1, 2, 3])
    assert kinds["JointState"] == 2 and kinds["CameraInfo"] == 2 and kinds["TfMessage"] == 2
    # truncated payloads (30-byte Image, 10-byte JPEG): counted as bad, never a crash or zeros
    assert len(images) == 4 and all(decode_image(i) is None for i in images)


def test_all_types_bag_through_the_stage_counts_bad_frames(bags, tmp_path):
    """A 3-joint arm config on the all-types bag: every frame is undecodable -> one-line error."""
    from skelpipe.stages.ingest_robot import IngestRobotConfig, run_ingest_robot

    urdf = tmp_path / "arm3.urdf"
    joints = "".join(
        f'<joint name="joint{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
        f'<origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
        for i in (1, 2, 3))
    links = "".join(f'<link name="l{i}"/>' for i in range(4))
    urdf.write_text(f'<robot name="arm3">{links}{joints}</robot>')
    cfg = tmp_path / "arm3.yaml"
    cfg.write_text(f"""name: arm3
arms:
  right: {{urdf: {urdf}, flange_link: l3, joint_names: [joint1, joint2, joint3]}}
joint_state_topics: [/test/sensor_msgs/joint_state]
camera:
  image_topic: /test/sensor_msgs/image
  info_topic: /test/sensor_msgs/camera_info
  extrinsics: {{xyz: [1, 0, 0]}}
sync: {{max_gap_periods: 1000}}
""")
    with pytest.raises(BadInput, match="no usable frames.*undecodable_image 2") as info:
        run_ingest_robot(IngestRobotConfig(bags=(bags / "ros2_all_types_sqlite3",), embodiment=str(cfg), out=tmp_path / "ds",
                              quiet=True))
    assert "\n" not in info.value.one_line()
    assert not (tmp_path / "ds").exists()


def test_raw_image_and_sqlite3_synthetic(tmp_path):
    truth = write_synthetic_bag(tmp_path / "s", SynthSpec(fmt="ros2_sqlite3", compressed=False, duration_s=0.3))
    with open_bag(truth.path) as bag:
        frames = [decode_image(m.msg) for m in bag.messages(["/camera/color/image_raw"])]
    assert len(frames) == len(truth.camera_stamps_ns) and all(f.shape == (240, 320, 3) for f in frames)
    # rgb8 decodes exactly (no compression): the frame counter pixel colour is the rendered one
    assert frames[0].dtype == np.uint8 and frames[0][0, 0].tolist() == [40, 40, 40]


def test_not_a_recording(tmp_path):
    p = tmp_path / "x.txt"
    p.write_text("hello")
    with pytest.raises(BadInput, match="not a recording"):
        open_bag(p)
    with pytest.raises(BadInput, match="not found"):
        open_bag(tmp_path / "missing.mcap")
