"""`lift-human` end to end with the replay estimator: real mp4 in, packed dataset out, read back."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np
import pytest
import yaml
from human_helpers import FPS, HEIGHT, INTR, WIDTH, detections_from_truth, two_hand_motion, write_clip

from skelpipe.dataset import DatasetReader
from skelpipe.errors import BadConfig, BadInput
from skelpipe.human.estimators import EstimatorOptions
from skelpipe.human.estimators.replay import save_detections
from skelpipe.stages.lift_human import HandSize, LiftHumanConfig, run_lift_human

FRAMES = 24


def write_calibration(path: Path) -> Path:
    path.write_text(yaml.safe_dump({"image_width": WIDTH, "image_height": HEIGHT,
                                    "camera_matrix": {"rows": 3, "cols": 3, "data": INTR.K.reshape(-1).tolist()},
                                    "distortion_model": "plumb_bob", "distortion_coefficients":
                                    {"rows": 1, "cols": 5, "data": [0.0] * 5}}))
    return path


@pytest.fixture()
def clip_and_truth(tmp_path):
    clip = write_clip(tmp_path / "pour.mp4", FRAMES)
    truth = two_hand_motion(FRAMES)
    dets = detections_from_truth(truth, INTR)
    dets[5] = [d for d in dets[5] if d.handedness == "right"]  # the left hand is missed once
    save_detections(tmp_path / "pour.detections.json", dets, image_size=(WIDTH, HEIGHT))
    return clip, truth


def config(clip: Path, out: Path, **kw) -> LiftHumanConfig:
    base = dict(clips=(clip,), out=out, hand_size=HandSize.parse("0.18"), estimator="replay",
                task="pour water", quiet=True)
    base.update(kw)
    return LiftHumanConfig(**base)


def test_replay_clip_becomes_a_metric_episode(tmp_path, clip_and_truth):
    clip, truth = clip_and_truth
    out = tmp_path / "ds"
    result = run_lift_human(config(clip, out, intrinsics=write_calibration(tmp_path / "cam.yaml")))
    assert result.packed and not result.episodes[0].skipped
    reader = DatasetReader(out)
    assert reader.num_episodes == 1 and reader.tasks() == ["pour water"]
    kp = reader.keypoints(0)
    assert kp.shape == (FRAMES, 2, 21, 4)
    # slot 0 is the left hand (detections were listed right first), invalid in frame 5 only
    assert kp[5, 0, :, 3].sum() == 0 and kp[:, 1, :, 3].all()
    mask = np.ones(FRAMES, dtype=bool)
    mask[5] = False
    assert kp[mask, 0, :, 3].all()
    # metric depth in metres and pixels on the projection of the truth
    depth_err = np.abs(kp[mask, :, :, 2] - truth[mask, :, :, 2]) / truth[mask, :, :, 2]
    assert np.median(depth_err) < 0.01
    px = INTR.project(truth[mask].reshape(-1, 3))[:, :2].reshape(-1, 2, 21, 2)
    got = kp[mask, :, :, :2] * np.array([WIDTH, HEIGHT])
    assert np.median(np.linalg.norm(got - px, axis=-1)) < 1.0
    rmse = reader.column(0, "hand_fit.rmse_px")
    scale = reader.column(0, "hand_fit.scale")
    assert rmse.shape == (FRAMES, 2) and rmse[5, 0] == 0 and 0.2 < np.median(rmse[mask]) < 1.5
    np.testing.assert_allclose(scale[mask], 1 / 1.07, rtol=1e-4)  # the estimator's joints were x1.07
    meta = reader.episode_meta(0)
    assert meta["intrinsics_source"] == "calibration:cam.yaml"
    assert reader.intrinsics(0).fx == pytest.approx(INTR.fx)
    assert meta["keypoint_quality"][0][0] == "estimated" and meta["lift_report"]["hand_swaps"] == []
    frames = list(reader.iter_video(0))
    assert len(frames) == FRAMES and frames[0].shape == (HEIGHT, WIDTH, 3)
    # a rerun skips the finished episode
    again = run_lift_human(config(clip, out, intrinsics=tmp_path / "cam.yaml"))
    assert again.episodes[0].skipped


def test_assumed_fov_is_recorded(tmp_path, clip_and_truth, capsys):
    clip, _ = clip_and_truth
    run_lift_human(config(clip, tmp_path / "ds", fov_deg=60.0))
    assert "depth then scales with the FOV error" in " ".join(capsys.readouterr().err.split())
    meta = DatasetReader(tmp_path / "ds").episode_meta(0)
    assert meta["intrinsics_source"] == "assumed-fov:60"
    assert meta["intrinsics"]["fx"] == pytest.approx((WIDTH / 2) / np.tan(np.radians(30.0)))


def test_hand_size_parsing():
    assert HandSize.parse("left=0.172, right=0.185") == HandSize(0.172, 0.185)
    assert HandSize.parse(0.18) == HandSize(0.18, 0.18)
    with pytest.raises(BadConfig, match="centimetres"):
        HandSize.parse("18")
    with pytest.raises(BadConfig, match="outside"):
        HandSize.parse("0.05")
    with pytest.raises(BadConfig, match="both"):
        HandSize.parse("left=0.18")
    with pytest.raises(BadConfig, match="not a length"):
        HandSize.parse("big")


def test_not_a_video(tmp_path):
    fake = tmp_path / "notes.mp4"
    fake.write_text("this is not a video\n")
    with pytest.raises(BadInput, match="not a readable video|no video stream"):
        run_lift_human(config(fake, tmp_path / "ds"))
    assert not (tmp_path / "ds").exists()


def test_zero_frame_video(tmp_path):
    path = tmp_path / "empty.mp4"
    container = av.open(str(path), mode="w", format="mp4")   # a real mp4 with a header, no frames
    stream = container.add_stream("libx264", rate=FPS)
    stream.width, stream.height, stream.pix_fmt = WIDTH, HEIGHT, "yuv420p"
    container.start_encoding()
    container.close()
    assert path.stat().st_size > 0
    with pytest.raises(BadInput, match="no frames|not a readable video|no video stream"):
        run_lift_human(config(path, tmp_path / "ds"))


def test_clip_without_hands(tmp_path):
    clip = write_clip(tmp_path / "empty_scene.mp4", 10)
    save_detections(tmp_path / "empty_scene.detections.npz", [[] for _ in range(10)])
    with pytest.raises(BadInput, match="no hands found.*--allow-empty"):
        run_lift_human(config(clip, tmp_path / "ds"))
    run_lift_human(config(clip, tmp_path / "ds", allow_empty=True))
    kp = DatasetReader(tmp_path / "ds").keypoints(0)
    assert kp.shape == (10, 2, 21, 4) and not kp.any()


def test_finished_episodes_survive_a_failing_clip(tmp_path, clip_and_truth):
    clip, _ = clip_and_truth
    out = tmp_path / "ds"
    run_lift_human(config(clip, out))
    other = write_clip(tmp_path / "other.mp4", 8)
    with pytest.raises(BadInput, match="no replay detections"):
        run_lift_human(config(clip, out, clips=(clip, other)))
    assert DatasetReader(out).num_episodes == 1


def test_unknown_estimator_is_a_config_error(tmp_path, clip_and_truth):
    clip, _ = clip_and_truth
    with pytest.raises(BadConfig, match="estimator"):
        config(clip, tmp_path / "ds", estimator="openpose")
    with pytest.raises(BadInput, match="replay detections not found"):
        run_lift_human(config(clip, tmp_path / "ds", estimator_options=EstimatorOptions(detections=tmp_path / "x.json")))


def test_two_clips_in_parallel_workers(tmp_path, clip_and_truth):
    clip, _ = clip_and_truth
    second = write_clip(tmp_path / "second.mp4", 12)
    save_detections(tmp_path / "second.detections.npz",
                    detections_from_truth(two_hand_motion(12, seed=3), INTR), image_size=(WIDTH, HEIGHT))
    result = run_lift_human(config(clip, tmp_path / "ds", clips=(clip, second), workers=2))
    assert [e.key for e in result.episodes] == ["pour", "second"]
    reader = DatasetReader(tmp_path / "ds")
    assert reader.num_episodes == 2 and reader.keypoints(1).shape == (12, 2, 21, 4)
    assert reader.keypoints(1)[:, :, 0, 3].all()


def test_shards_then_pack_equal_one_run(tmp_path, clip_and_truth):
    from skelpipe.dataset import Dataset

    clip, _ = clip_and_truth
    second = write_clip(tmp_path / "second.mp4", 12)
    save_detections(tmp_path / "second.detections.npz",
                    detections_from_truth(two_hand_motion(12, seed=3), INTR), image_size=(WIDTH, HEIGHT))
    out = tmp_path / "sharded"
    for i in (1, 0):
        result = run_lift_human(config(clip, out, clips=(clip, second), shard=(i, 2)))
        assert not result.packed and [e.key for e in result.episodes] == [["pour", "second"][i]]
    ds = Dataset.open(out)
    with ds.lock():
        ds.pack()
    single = tmp_path / "single"
    run_lift_human(config(clip, single, clips=(clip, second)))
    a, b = DatasetReader(out), DatasetReader(single)
    assert a.num_episodes == b.num_episodes == 2
    for ep in range(2):
        np.testing.assert_array_equal(a.keypoints(ep), b.keypoints(ep))
    with pytest.raises(BadConfig, match="shard"):
        config(clip, out, shard=(2, 2))


# ---- replay detections that do not fit the clip (issue 12) ---------------------------------------

def _replay_cli(clip, out, *extra):
    from typer.testing import CliRunner

    from skelpipe.cli import app

    return CliRunner().invoke(app, ["lift-human", str(clip), "-o", str(out), "--hand-size", "0.18",
                                    "--estimator", "replay", "-q", *extra])


def _rewrite_frames(tmp_path, edit):
    import json

    path = tmp_path / "pour.detections.json"
    obj = json.loads(path.read_text())
    for f in obj["frames"]:
        edit(f)
    path.write_text(json.dumps(obj))
    return obj


def test_one_based_indices_are_an_error_not_a_silent_drop(tmp_path, clip_and_truth):
    clip, _ = clip_and_truth
    _rewrite_frames(tmp_path, lambda f: f.update(index=f["index"] + 1))  # a 1-based exporter
    r = _replay_cli(clip, tmp_path / "ds")
    lines = [l for l in r.output.splitlines() if l.startswith("skelpipe: error")]
    assert r.exit_code == 2 and len(lines) == 1 and "Traceback" not in r.output, r.output
    assert f"2 of {2 * FRAMES - 1} detections match no frame of the clip ({FRAMES} frames, indices 0..{FRAMES - 1}" in lines[0]
    assert "--allow-unmatched" in lines[0] and not (tmp_path / "ds").exists()
    # allowed: kept with a counted warning, recorded in the episode's estimator facts
    r = _replay_cli(clip, tmp_path / "ds", "--allow-unmatched")
    assert r.exit_code == 0, r.output
    assert "dropped 2 of" in " ".join(r.output.split())
    assert DatasetReader(tmp_path / "ds").episode_meta(0)["estimator"]["unmatched_detections"] == 2


def test_nothing_matching_says_so_not_no_hands(tmp_path, clip_and_truth):
    clip, _ = clip_and_truth
    _rewrite_frames(tmp_path, lambda f: f.update(index=f["index"] + 1000))
    r = _replay_cli(clip, tmp_path / "ds", "--allow-unmatched")
    assert r.exit_code == 2
    assert "no detection matches a frame of the clip" in r.output and "no hands found" not in r.output


def test_detections_by_timestamp_match_by_time(tmp_path, clip_and_truth):
    clip, _ = clip_and_truth
    assert _replay_cli(clip, tmp_path / "by_index").exit_code == 0
    # times with a little jitter (< half a frame) instead of indices
    _rewrite_frames(tmp_path, lambda f: f.update(timestamp_s=f.pop("index") / FPS + 0.004))
    r = _replay_cli(clip, tmp_path / "by_time")
    assert r.exit_code == 0, r.output
    a, b = DatasetReader(tmp_path / "by_index"), DatasetReader(tmp_path / "by_time")
    assert np.array_equal(a.keypoints(0), b.keypoints(0))
    assert b.episode_meta(0)["estimator"]["keyed_by"] == "timestamp_s"


def test_every_missing_key_of_a_detection_is_named_with_its_frame(tmp_path, clip_and_truth):
    clip, _ = clip_and_truth

    def edit(f):
        if f["index"] == 7:
            del f["hands"][0]["keypoints_px"], f["hands"][0]["joints_rel"]
    _rewrite_frames(tmp_path, edit)
    r = _replay_cli(clip, tmp_path / "ds")
    assert r.exit_code == 2
    assert "frames[7] (index 7) hands[0]: missing keypoints_px, joints_rel" in r.output


@pytest.mark.parametrize("executor", ["datatrove", "ray"])
def test_executors_give_the_local_dataset(tmp_path, clip_and_truth, executor):
    """lift-human on datatrove's local executor and a local Ray cluster: the local pool's bytes."""
    pytest.importorskip("datatrove", reason="the 'cluster' extra is not installed")
    pytest.importorskip(executor, reason="the 'cluster' extra is not installed")
    import hashlib

    from skelpipe.execution import ExecutorOptions

    clip, _ = clip_and_truth
    second = write_clip(tmp_path / "second.mp4", 12)
    save_detections(tmp_path / "second.detections.npz",
                    detections_from_truth(two_hand_motion(12, seed=3), INTR), image_size=(WIDTH, HEIGHT))

    def digest(root: Path) -> dict[str, str]:
        return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
                for sub in ("meta", "data", "videos") for p in sorted((root / sub).rglob("*")) if p.is_file()}

    run_lift_human(config(clip, tmp_path / "local", clips=(clip, second)))
    result = run_lift_human(config(clip, tmp_path / executor, clips=(clip, second),
                        executor=ExecutorOptions(executor=executor, tasks=2, workers=2)))
    assert result.packed and [e.key for e in result.episodes] == ["pour", "second"]
    assert digest(tmp_path / executor) == digest(tmp_path / "local") and len(digest(tmp_path / "local")) >= 7
