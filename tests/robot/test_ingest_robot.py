"""End to end: synthetic bimanual bags (rosbags writers) -> dataset; keypoints and actions checked
against an independent computation (yourdfpy FK + cv2.projectPoints)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from robot_helpers import cv_project, joints_at, reference_ee, reference_keypoints_base

from skelpipe.dataset import DatasetReader
from skelpipe.errors import BadConfig, BadInput
from skelpipe.robot.embodiment import load_embodiment
from skelpipe.robot.synth import SynthSpec, write_synthetic_bag
from skelpipe.rotation6d import rotation_6d
from skelpipe.stages.ingest_robot import IngestRobotConfig, make_demo_bag, run_ingest_robot

EMB = "fr3_xhand"


def _ingest(bags, out, **kw):
    cfg = IngestRobotConfig(bags=tuple(Path(b) for b in bags), embodiment=kw.pop("embodiment", EMB),
                            out=out, task="stack cups", quiet=True, **kw)
    return run_ingest_robot(cfg)


@pytest.fixture(scope="module")
def two_bags(tmp_path_factory):
    """A ROS 2 MCAP and a ROS 1 bag, jittered stamps, dropped frames, distortion."""
    d = tmp_path_factory.mktemp("bags")
    t2 = write_synthetic_bag(d / "ros2", SynthSpec(fmt="ros2_mcap", duration_s=1.5, seed=1))
    t1 = write_synthetic_bag(d / "r1.bag", SynthSpec(fmt="ros1", duration_s=1.5, seed=2, drop_frames=(3, 4, 30),
                                                      tf_dynamic=True))
    ds = d / "ds"
    result = _ingest([t2.path, t1.path], ds)
    return t2, t1, ds, result


def _check_episode(reader, ep, truth):
    emb = load_embodiment(EMB)
    kp = reader.keypoints(ep)  # (T, 2, 21, 4)
    stamps = reader.column(ep, "source_timestamp").reshape(-1)
    # every written camera frame but the last (its action needs a later frame) is kept
    written = truth.camera_stamps_ns
    assert len(kp) == len(written) - 1
    assert stamps.dtype == np.int64 and np.array_equal(stamps, written[:-1])  # int64 ns: exact
    intr = reader.intrinsics(ep)
    assert intr == truth.intrinsics  # no resize configured
    meta = reader.episode_meta(ep)
    T_bc = np.array(meta["extrinsics"]["T_base_camera"])
    assert np.allclose(T_bc, truth.T_base_camera, atol=1e-9)  # through TF: static + (ROS 1) dynamic edge
    W, H = intr.width, intr.height
    max_px, max_d = 0.0, 0.0
    for i in range(0, len(kp), 7):
        q = joints_at(truth, int(written[i]))
        ref = reference_keypoints_base(emb, q).reshape(-1, 3)
        px, depth = cv_project(ref, truth.T_base_camera, truth.intrinsics.K, truth.intrinsics.dist_array[:5])
        got = kp[i].reshape(-1, 4)
        assert got[:, 3].all()  # the camera sees both hands
        assert np.all((got[:, 0] > 0) & (got[:, 0] < 1) & (got[:, 1] > 0) & (got[:, 1] < 1))
        max_px = max(max_px, np.abs(got[:, 0] * W - px[:, 0]).max(), np.abs(got[:, 1] * H - px[:, 1]).max())
        max_d = max(max_d, np.abs(got[:, 2] - depth).max())
    assert max_px < 0.01, max_px
    assert max_d < 1e-4, max_d
    return emb, stamps


def test_keypoints_match_independent_fk_and_projection(two_bags):
    t2, t1, ds, result = two_bags
    reader = DatasetReader(ds)
    assert reader.num_episodes == 2
    for ep, truth in enumerate((t2, t1)):
        _check_episode(reader, ep, truth)
    q = reader.episode_meta(0)["keypoint_quality"]
    assert len(q) == 2 and q[0].count("physical") == 16 and q[0].count("interpolated") == 5


def test_actions_are_the_next_frames_ee_pose_and_hand_joints(two_bags):
    t2, _, ds, _ = two_bags
    reader = DatasetReader(ds)
    emb = load_embodiment(EMB)
    action = reader.column(0, "action")
    state = reader.column(0, "observation.state")
    assert action.shape[1] == 42 and state.shape[1] == 38
    names = reader.info["features"]["action"]["names"]
    assert names[:9] == ["left.ee.x", "left.ee.y", "left.ee.z", "left.ee.r11", "left.ee.r21", "left.ee.r31",
                         "left.ee.r12", "left.ee.r22", "left.ee.r32"]
    stamps = t2.camera_stamps_ns
    for i in (0, 10, len(action) - 1):
        q_next = joints_at(t2, int(stamps[i + 1]))  # the state of the next kept frame
        for s, side in enumerate(("left", "right")):
            T = reference_ee(emb, q_next, side)
            a = action[i, s * 21:(s + 1) * 21]
            assert np.allclose(a[:3], T[:3, 3], atol=1e-5)
            assert np.allclose(a[3:9], rotation_6d(T[:3, :3]), atol=1e-5)
            hand = [q_next[n] for n in emb.hands[side].recorded_names()]
            assert np.allclose(a[9:], hand, atol=1e-5)
        # observation.state is the synchronised (interpolated) joint state of this frame
        q_now = joints_at(t2, int(stamps[i]))
        assert np.allclose(state[i], [q_now[n] for n in emb.recorded_joint_names()], atol=1e-5)


def test_sync_report_counts_drops(two_bags):
    _, _, ds, result = two_bags
    reader = DatasetReader(ds)
    sync = reader.episode_meta(1)["sync"]
    assert sync["frames_seen"] == 45 - 3  # 3 frames never written
    assert sync["dropped_by_reason"] == {"no_action": 1}
    assert 0 < sync["p95_abs_dt_s"] <= 0.005 and 0.0099 < sync["largest_joint_gap_s"] < 0.0101
    assert result.episodes[0]["frames"] == 45 - 2 - 1  # default drops (5, 17), last frame
    # images missing from the camera's own sequence (never recorded), counted from the stamps' period
    assert sync["camera_frames_missing"] == 3
    assert reader.episode_meta(0)["sync"]["camera_frames_missing"] == 2
    assert "3 missing from the camera's sequence" in result.episodes[1]["summary"]


def test_rerun_skips_done_episodes(two_bags):
    t2, t1, ds, _ = two_bags
    again = _ingest([t2.path, t1.path], ds)
    assert [e["skipped"] for e in again.episodes] == [True, True]


def test_gap_nan_zero_clock_and_resize_crop(tmp_path):
    spec = SynthSpec(fmt="ros2_mcap", duration_s=1.5, seed=3, header_clock="zero", gap=(0.5, 0.2),
                     nan_frames=((1.0, 1.1),), stamp_jitter_s=0.0, log_latency_s=0.0, drop_frames=())
    truth = write_synthetic_bag(tmp_path / "b", spec)
    result = _ingest([truth.path], tmp_path / "ds", overrides=("camera.resize={width: 160, height: 160, mode: crop}",))
    reader = DatasetReader(tmp_path / "ds")
    sync = reader.episode_meta(0)["sync"]
    assert any("zero" in w for w in sync["warnings"])  # header stamps replaced by log time
    assert set(sync["clocks"].values()) == {"log"}
    d = sync["dropped_by_reason"]
    assert d["joint_state_gap"] >= 5 and d["non_finite_joints"] >= 2
    intr = reader.intrinsics(0)
    assert (intr.width, intr.height) == (160, 160)
    expected = truth.intrinsics.cropped(40, 0, 240, 240).resized(160, 160)
    assert np.allclose([intr.fx, intr.cx, intr.cy], [expected.fx, expected.cx, expected.cy])
    assert reader.episode_meta(0)["frame_transform"]["crop_xywh"] == [40, 0, 240, 240]
    # keypoints of a kept frame, against the independent projection into the cropped frame
    emb = load_embodiment(EMB)
    kp = reader.keypoints(0)
    log = reader.column(0, "source_timestamp").reshape(-1)[3]  # log-time clock: joint samples' log == stamp here
    q = joints_at(truth, int(log))
    ref = reference_keypoints_base(emb, q).reshape(-1, 3)
    px, depth = cv_project(ref, truth.T_base_camera, expected.K, expected.dist_array[:5])
    got = kp[3].reshape(-1, 4)
    assert np.abs(got[:, 0] * 160 - px[:, 0]).max() < 0.05  # log times carry sub-ms reader jitter
    assert np.abs(got[:, 2] - depth).max() < 1e-3
    assert result.episodes[0]["frames"] == len(kp) == sync["frames_kept"]


def test_command_actions_use_latest_command_not_future(tmp_path):
    truth = write_synthetic_bag(tmp_path / "b", SynthSpec(fmt="ros1", duration_s=1.0, commands=True, seed=4))
    out = tmp_path / "ds"
    _ingest([truth.path], out, overrides=(
        "actions.source=command", "actions.command_topics=[/arm/joint_command, /hand/joint_command]",
        "actions.max_age_s=0.05"))
    reader = DatasetReader(out)
    emb = load_embodiment(EMB)
    a = reader.column(0, "action")
    stamps = reader.column(0, "source_timestamp").reshape(-1)
    # the command written at joint stamp s is the trajectory at s + lead; take the latest s <= t
    st, _ = truth.joint_samples["/arm/joint_states"]
    i = 5
    s = st[st <= stamps[i]].max()
    from skelpipe.robot.synth import _limits, joint_trajectory

    names = truth.joint_topics["/hand/joint_states"]
    hs, _ = truth.joint_samples["/hand/joint_states"]
    h = hs[hs <= stamps[i]].max()
    cq = joint_trajectory(names, _limits(emb), np.array([(h - hs[0]) / 1e9 - 0.02 + 0.01 / 3 + 0.05]), seed=5)
    # hand joints of the left side are the first 12 hand names
    assert np.allclose(a[i, 9:21], cq[0, :12], atol=1e-6)
    assert s <= stamps[i]


def test_demo_bag_ingests(tmp_path):
    bag = make_demo_bag(tmp_path / "demo_bag", duration_s=1.0)
    assert bag.suffix == ".mcap" and bag.is_file()
    res = _ingest([bag], tmp_path / "ds")
    assert res.episodes[0]["frames"] == 30 - 2 - 1  # 2 dropped frames, the last needs a later one


# ---- bad input: one-line errors, no partial dataset ----------------------------------------

@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    return write_synthetic_bag(d / "b", SynthSpec(fmt="ros2_mcap", duration_s=0.5, seed=7))


def _assert_fails(exc_type, bags, out, match, **kw):
    with pytest.raises(exc_type, match=match) as info:
        _ingest(bags, out, **kw)
    assert "\n" not in info.value.one_line()
    assert not out.exists()
    return info.value


def test_missing_topic(small_bag, tmp_path):
    _assert_fails(BadInput, [small_bag.path], tmp_path / "ds", "camera image topic '/nope'",
                  overrides=("camera.image_topic=/nope",))


def test_joint_name_absent_from_urdf(small_bag, tmp_path):
    e = _assert_fails(BadConfig, [small_bag.path], tmp_path / "ds", r"arms\.left\.joint_names\[0\]",
                      overrides=("arms.left.joint_names=[fr3_jointX, fr3_joint2, fr3_joint3, fr3_joint4, "
                                 "fr3_joint5, fr3_joint6, fr3_joint7]",))
    assert "not a movable joint" in e.problem


def test_urdf_lacking_mapped_link(small_bag, tmp_path):
    _assert_fails(BadConfig, [small_bag.path], tmp_path / "ds", r"hands\.right\.keypoints\.thumb_tip",
                  overrides=("hands.right.keypoints.thumb_tip=right_hand_no_such_link",))


def test_typo_key(small_bag, tmp_path):
    e = _assert_fails(BadConfig, [small_bag.path], tmp_path / "ds", "did you mean 'joint_names'",
                      overrides=("arms.left.jiont_names=[a]",))
    assert "arms.left.jiont_names: unknown key" in e.one_line()


def test_truncated_mcap(small_bag, tmp_path):
    data = small_bag.path.read_bytes()
    rng = np.random.default_rng(0)
    for k in range(3):
        cut = int(rng.integers(len(data) // 4, len(data) - 10))
        bad = tmp_path / f"cut{k}.mcap"
        bad.write_bytes(data[:cut])
        _assert_fails(BadInput, [bad], tmp_path / f"ds{k}", r"truncated|no image|no JointState|no usable")


def test_empty_bag(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    _assert_fails(BadInput, [empty], tmp_path / "ds", "empty")
    # a valid rosbag2 with no messages at all
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(tmp_path / "nomsg", version=9, storage_plugin=StoragePlugin.MCAP):
        pass
    _assert_fails(BadInput, [tmp_path / "nomsg"], tmp_path / "ds2", "empty bag|no .*topics")


def test_nan_joints_everywhere_is_an_error_not_an_empty_episode(tmp_path):
    truth = write_synthetic_bag(tmp_path / "b", SynthSpec(fmt="ros2_mcap", duration_s=0.5, nan_frames=((-1, 9),)))
    _assert_fails(BadInput, [truth.path], tmp_path / "ds", "no usable frames.*non_finite_joints")


def test_failure_keeps_existing_dataset(small_bag, two_bags, tmp_path):
    t2, _, ds, _ = two_bags
    before = json.loads((ds / "meta" / "info.json").read_text())["total_episodes"]
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(small_bag.path.read_bytes()[:3000])
    with pytest.raises(BadInput):
        _ingest([bad], ds)
    assert json.loads((ds / "meta" / "info.json").read_text())["total_episodes"] == before


def test_worker_payload_pickles_for_process_pools(small_bag):
    import pickle

    from skelpipe.stages.ingest_robot import _Job, ingest_worker

    job = _Job(str(small_bag.path), str(load_embodiment(EMB).path), {"sync.max_gap_periods": 4}, "t", 32, "0" * 64)
    assert pickle.loads(pickle.dumps(job)) == job
    assert pickle.loads(pickle.dumps(ingest_worker)) is ingest_worker  # a top-level function


def test_calibration_files_instead_of_camera_info_and_tf(small_bag, tmp_path):
    """Intrinsics from a ROS calibration YAML and T_base_camera from a matrix file give the same
    keypoints as CameraInfo + TF."""
    intr = small_bag.intrinsics
    calib = tmp_path / "calib.yaml"
    calib.write_text(
        f"image_width: {intr.width}\nimage_height: {intr.height}\ncamera_matrix: {{rows: 3, cols: 3, data: "
        f"{intr.K.reshape(-1).tolist()}}}\ndistortion_model: plumb_bob\n"
        f"distortion_coefficients: {{rows: 1, cols: 5, data: {intr.dist_array[:5].tolist()}}}\n")
    ext = tmp_path / "T_base_camera.yaml"
    ext.write_text(f"matrix: {small_bag.T_base_camera.tolist()}\n")
    _ingest([small_bag.path], tmp_path / "a")
    _ingest([small_bag.path], tmp_path / "b", overrides=(
        "camera.info_topic=null", f"camera.intrinsics_file={calib}", f"camera.extrinsics={{file: {ext}}}"))
    a, b = DatasetReader(tmp_path / "a"), DatasetReader(tmp_path / "b")
    assert b.episode_meta(0)["extrinsics"]["source"] == "config"
    assert np.abs(a.keypoints(0) - b.keypoints(0)).max() < 1e-6


def test_simulation_clock_with_dynamic_tf_falls_back_to_log_time(tmp_path):
    truth = write_synthetic_bag(tmp_path / "b.bag", SynthSpec(fmt="ros1", duration_s=0.6, header_clock="sim",
                                                              tf_dynamic=True, seed=9))
    res = _ingest([truth.path], tmp_path / "ds")
    meta = DatasetReader(tmp_path / "ds").episode_meta(0)
    assert any("another clock" in w for w in meta["sync"]["warnings"])
    assert np.allclose(np.array(meta["extrinsics"]["T_base_camera"]), truth.T_base_camera, atol=1e-9)
    assert res.episodes[0]["frames"] >= len(truth.camera_stamps_ns) - 3


def test_two_workers_give_the_same_bytes_as_one(tmp_path):
    import hashlib

    bags = [write_synthetic_bag(tmp_path / f"bag{i}", SynthSpec(fmt="ros2_mcap", duration_s=1.0, seed=10 + i)).path
            for i in range(2)]
    digests = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        run_ingest_robot(IngestRobotConfig(bags=tuple(bags), embodiment=EMB, out=out, quiet=True, workers=workers))
        digests.append({str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
                        for sub in ("meta", "data", "videos") for p in sorted((out / sub).rglob("*")) if p.is_file()})
    assert digests[0] == digests[1]
    assert DatasetReader(tmp_path / "w2").num_episodes == 2


def test_tf_parent_must_be_the_base_frame(small_bag, tmp_path):
    _assert_fails(BadConfig, [small_bag.path], tmp_path / "ds", r"camera\.extrinsics\.tf\.parent: 'world' is not base_frame 'base'",
                  overrides=("camera.extrinsics.tf.parent=world", ))


def test_tf_frame_not_in_tree_names_the_frames_it_has(small_bag, tmp_path):
    """Every frame would be dropped (no_camera_transform): say which frames the TF tree has."""
    e = _assert_fails(BadInput, [small_bag.path], tmp_path / "ds",
                      r"frame 'camera_optical' is not in the recording's TF tree \(it has: base, camera_color_optical_frame, camera_link\)",
                      overrides=("camera.extrinsics.tf.child=camera_optical", ))
    assert str(small_bag.path) in e.one_line()


def test_observed_actions_hold_the_last_state_when_asked(small_bag, tmp_path):
    """actions.last_frames=hold keeps every frame; the last one's action is its own state's (= the
    action the frame before it got); the sync report says so. The default drops it, and says that."""
    held, dropped = tmp_path / "held", tmp_path / "dropped"
    _ingest([small_bag.path], held, overrides=("actions.last_frames=hold",))
    _ingest([small_bag.path], dropped)
    rh, rd = DatasetReader(held), DatasetReader(dropped)
    written = small_bag.camera_stamps_ns
    ah, ad = rh.column(0, "action"), rd.column(0, "action")
    assert len(ah) == len(written) and len(ad) == len(written) - 1
    assert np.array_equal(ah[:-1], ad)  # the same actions where both have one
    assert np.array_equal(ah[-1], ah[-2])  # the last frame holds the last state
    sh, sd = rh.episode_meta(0)["sync"], rd.episode_meta(0)["sync"]
    assert (sh["last_frames"], sh["actions_held"], sh["dropped_by_reason"].get("no_action", 0)) == ("hold", 1, 0)
    assert (sd["last_frames"], sd["actions_held"], sd["dropped_by_reason"]["no_action"]) == ("drop", 0, 1)
    assert rh.episode_meta(0)["action"]["last_frames"] == "hold"


def test_camera_resize_is_the_overlay_frame_transform(small_bag, tmp_path):
    """One geometry: a camera.resize crop dataset equals the uncropped dataset mapped by the
    FrameTransform its episode record describes (keypoints, intrinsics, frames)."""
    from skelpipe.frame_transform import FrameTransform

    plain, crop = tmp_path / "plain", tmp_path / "crop"
    _ingest([small_bag.path], plain)
    _ingest([small_bag.path], crop, overrides=("camera.resize={width: 160, height: 120, mode: crop}",))
    rp, rc = DatasetReader(plain), DatasetReader(crop)
    rec = rc.episode_meta(0)["frame_transform"]
    (w, h), (cw, ch) = rec["source_size"], rec["size"]
    t = FrameTransform.create("centre_crop", w, h, cw, ch)
    assert list(t.crop_xywh) == rec["crop_xywh"]
    assert t.intrinsics(rp.intrinsics(0)) == rc.intrinsics(0)
    assert np.allclose(t.keypoints(rp.keypoints(0)), rc.keypoints(0), atol=2e-6)
    a, b = next(rp.iter_video(0, count=1)), next(rc.iter_video(0, count=1))
    assert np.abs(t.image(a).astype(int) - b.astype(int)).mean() < 3.0  # video codec noise only
