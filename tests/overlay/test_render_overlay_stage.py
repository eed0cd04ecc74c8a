"""The render-overlay stage on datasets written through the dataset API (synthetic and real frames)."""

from __future__ import annotations

import json
from itertools import islice
from pathlib import Path

import numpy as np
import pytest
from synthetic_hands import flat_hand, project_hands, textured_frame

from skelpipe.camera import Intrinsics
from skelpipe.dataset import Dataset, DatasetReader, DatasetSpec, Feature
from skelpipe.dataset.validate import validate
from skelpipe.errors import BadConfig, BadDataset, SkelpipeError
from skelpipe.execution import run_jobs
from skelpipe.execution.work import EpisodeJob
from skelpipe.keypoints import empty, to_flat
from skelpipe.overlay import FrameTransform
from skelpipe.skeleton import keypoint_colour
from skelpipe.stages.render_overlay import (
    OVERLAY_FEATURE,
    RenderOverlayConfig,
    assert_overlay_correct,
    run_render_overlay,
    verify_overlay,
)
from skelpipe.video import iter_frames

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
ASL_VIDEO = SHARED / "human" / "tfjs_models" / "asl_hand.25fps.mp4"
ASL_KEYPOINTS = SHARED / "human" / "tfjs_models" / "asl_hand.full.json"

W, H, FPS, T = 320, 240, 30, 9
INTR = Intrinsics(300.0, 300.0, 159.5, 119.5, W, H)
STATE_NAMES = [f"joint_{i}" for i in range(3)]


def synthetic_episode(writer, payload):
    """Worker: T frames of two hands moving towards the camera over a textured background."""
    seed, record_intrinsics, robot = payload
    intr = INTR
    writer.set_task("wave both hands")
    for t in range(T):
        depth = 0.7 - 0.03 * t
        hands = np.stack([flat_hand((-0.08, 0.07, depth), mirror=True, tilt_depth_m=0.3),
                          flat_hand((0.08, 0.07, depth + 0.05), tilt_depth_m=-0.2)])
        keypoints = project_hands(hands, intr)
        frame = {"observation.images.rgb": textured_frame(W, H, seed=seed + t),
                 "observation.keypoints": to_flat(keypoints)}
        if robot:
            frame["observation.state"] = np.full(3, 0.1 * t, np.float32)
            frame["action"] = np.full(3, 0.1 * (t + 1), np.float32)
        writer.add_frame(frame)
    writer.meta["source"] = f"synthetic-{seed}"
    if record_intrinsics:
        writer.meta["intrinsics"] = intr.to_json()
    return {"frames": T}


def make_dataset(root: Path, kind: str = "human", episodes: int = 2, record_intrinsics: bool = True) -> Path:
    robot = kind == "robot"
    extra = (Feature.vector("observation.state", STATE_NAMES), Feature.vector("action", STATE_NAMES)) if robot else ()
    spec = DatasetSpec(kind=kind, fps=FPS, image_width=W, image_height=H,
                       robot_type="fr3_xhand" if robot else "human", extra_features=extra)
    ds = Dataset.create_or_open(root, spec)
    jobs = [EpisodeJob(key=f"ep{i}", identity=f"synthetic-{i}", payload=(10 * i, record_intrinsics, robot))
            for i in range(episodes)]
    run_jobs(ds, jobs, synthetic_episode, workers=1, quiet=True)
    ds.pack()
    return root


@pytest.mark.parametrize("kind", ["human", "robot"])
def test_overlay_video_has_one_frame_per_frame_and_matches_a_fresh_render(tmp_path, kind):
    root = make_dataset(tmp_path / kind, kind)
    result = run_render_overlay(RenderOverlayConfig(dataset=root, quiet=True))
    assert (result.episodes, result.rendered, result.skipped, result.frames) == (2, 2, 0, 2 * T)
    assert result.packed
    reader = DatasetReader(root)
    feature = reader.info["features"][OVERLAY_FEATURE]
    assert feature["dtype"] == "video" and feature["shape"] == [384, 384, 3]
    for ep in range(reader.num_episodes):
        frames = list(reader.iter_video(ep, OVERLAY_FEATURE))
        assert len(frames) == T and frames[0].shape == (384, 384, 3)
        meta = reader.episode_meta(ep)["overlay"]
        assert meta["frame_transform"]["mode"] == "resize"
        assert Intrinsics.from_json(meta["intrinsics"]) == INTR.resized(384, 384)
    assert_overlay_correct(root)  # PSNR >= 35 dB per frame, counts, marker colours
    assert validate(root) == []
    if kind == "robot":
        assert reader.column(0, "action").shape == (T, 3)


def test_drawn_wrist_lands_on_its_resized_uv(tmp_path):
    root = make_dataset(tmp_path / "ds", episodes=1)
    run_render_overlay(RenderOverlayConfig(dataset=root, quiet=True))
    reader = DatasetReader(root)
    keypoints = reader.keypoints(0)
    transform = FrameTransform.create("resize", W, H, 384, 384)
    frame = next(reader.iter_video(0, OVERLAY_FEATURE))
    x, y = transform.pixels(keypoints[0, 1, 0, :2] * [W, H])  # right wrist: drawn above its own bones
    patch = frame[int(round(y)) - 1:int(round(y)) + 2, int(round(x)) - 1:int(round(x)) + 2]
    assert np.abs(patch.reshape(-1, 3).mean(0) - keypoint_colour(1, 0)).max() < 40


def test_rerun_skips_up_to_date_episodes_and_a_new_style_rerenders(tmp_path):
    root = make_dataset(tmp_path / "ds")
    run_render_overlay(RenderOverlayConfig(dataset=root, quiet=True))
    pack_before = (root / "meta" / "info.json").resolve()
    again = run_render_overlay(RenderOverlayConfig(dataset=root, quiet=True))
    assert (again.rendered, again.skipped, again.packed) == (0, 2, False)
    assert (root / "meta" / "info.json").resolve() == pack_before
    bold = run_render_overlay(RenderOverlayConfig(dataset=root, style="bold", quiet=True, workers=2))
    assert (bold.rendered, bold.skipped, bold.packed) == (2, 0, True)
    assert DatasetReader(root).episode_meta(1)["overlay"]["style"] == "bold"
    assert_overlay_correct(root)


def test_centre_crop_is_recorded_and_consistent(tmp_path):
    root = make_dataset(tmp_path / "ds", episodes=1)
    run_render_overlay(RenderOverlayConfig(dataset=root, width=256, height=256, frame_transform="centre_crop", quiet=True))
    reader = DatasetReader(root)
    transform = FrameTransform.from_json(reader.episode_meta(0)["overlay"]["frame_transform"])
    assert (transform.mode, transform.crop_x0, transform.crop_width) == ("centre_crop", 40, 240)
    assert reader.info["features"][OVERLAY_FEATURE]["shape"] == [256, 256, 3]
    assert_overlay_correct(root)


def test_verify_catches_a_wrong_overlay(tmp_path):
    root = make_dataset(tmp_path / "ds", episodes=1)
    run_render_overlay(RenderOverlayConfig(dataset=root, quiet=True))
    # swap the recorded style for another one: the stored video no longer matches a fresh render
    skelpipe_json = root / "meta" / "skelpipe.json"
    obj = json.loads(skelpipe_json.read_text())
    obj["episodes"][0]["meta"]["overlay"]["style_params"]["joint_radius_m"] = 0.012  # 8 -> 12 mm
    skelpipe_json.write_text(json.dumps(obj))
    report = verify_overlay(root)
    assert not report.ok and any("PSNR" in p for p in report.problems)


def test_bad_options_and_datasets_raise_user_errors(tmp_path):
    root = make_dataset(tmp_path / "ds", episodes=1)
    with pytest.raises(BadConfig, match="style"):
        run_render_overlay(RenderOverlayConfig(dataset=root, style="neon"))
    with pytest.raises(BadConfig, match="width: must be a positive even number"):
        run_render_overlay(RenderOverlayConfig(dataset=root, width=383, height=383))
    with pytest.raises(BadConfig, match="^size: must be a positive even number"):
        RenderOverlayConfig(dataset=root, size=383)
    with pytest.raises(BadConfig, match="frame-transform"):
        run_render_overlay(RenderOverlayConfig(dataset=root, frame_transform="stretch"))
    with pytest.raises(BadDataset):
        run_render_overlay(RenderOverlayConfig(dataset=tmp_path / "missing"))
    (tmp_path / "plain").mkdir()
    with pytest.raises(BadDataset):
        run_render_overlay(RenderOverlayConfig(dataset=tmp_path / "plain"))
    bare = make_dataset(tmp_path / "bare", episodes=1, record_intrinsics=False)
    with pytest.raises(BadDataset, match="intrinsics"):
        run_render_overlay(RenderOverlayConfig(dataset=bare, quiet=True))
    assert OVERLAY_FEATURE not in DatasetReader(bare).info["features"]  # nothing half-written


# ---- real frames and real reference keypoints --------------------------------------------

ASL_FRAMES = 8
ASL_W, ASL_H = 620, 1080


def asl_episode(writer, payload):
    """Real video frames with MediaPipe's reference keypoints of the right hand (pixels);
    depth: an assumed 0.45 m at the wrist plus MediaPipe's relative z at the image scale."""
    video, keypoints_json, intr_json = payload
    intr = Intrinsics.from_json(intr_json)
    reference = json.loads(Path(keypoints_json).read_text())
    writer.set_task("fingerspell")
    for t, rgb in enumerate(islice(iter_frames(video), ASL_FRAMES)):
        points = np.asarray(reference[t], dtype=np.float64)  # (21, 3): x px, y px, relative z
        kp = empty(1)[0]
        kp[1, :, 0] = points[:, 0] / ASL_W
        kp[1, :, 1] = points[:, 1] / ASL_H
        kp[1, :, 2] = 0.45 + 0.45 * points[:, 2] / intr.fx
        kp[1, :, 3] = 1.0
        writer.add_frame({"observation.images.rgb": rgb, "observation.keypoints": to_flat(kp)})
    writer.meta.update({"source": str(video), "intrinsics": intr.to_json()})
    return {}


@pytest.mark.skipif(not ASL_VIDEO.is_file(), reason="../shared/data is not available")
def test_real_video_with_reference_keypoints(tmp_path):
    intr = Intrinsics.from_fov(ASL_W, ASL_H, 60.0)
    ds = Dataset.create_or_open(tmp_path / "asl", DatasetSpec(kind="human", fps=25, image_width=ASL_W,
                                                                image_height=ASL_H))
    run_jobs(ds, [EpisodeJob("asl", "asl-8", (str(ASL_VIDEO), str(ASL_KEYPOINTS), intr.to_json()))],
             asl_episode, workers=1, quiet=True)
    ds.pack()
    result = run_render_overlay(RenderOverlayConfig(dataset=ds.root, quiet=True))
    assert result.frames == ASL_FRAMES
    report = assert_overlay_correct(ds.root)
    # on real footage even the RGB PSNR, chroma subsampling included, stays above 35 dB
    assert min(report.psnr_rgb_db) >= 35.0
    reader = DatasetReader(ds.root)
    transform = FrameTransform.create("resize", ASL_W, ASL_H, 384, 384)
    first = next(reader.iter_video(0, OVERLAY_FEATURE))
    plain = transform.image(next(reader.iter_video(0, "observation.images.rgb")))
    changed = np.abs(first.astype(int) - plain).max(axis=-1) > 60
    ys, xs = np.nonzero(changed)
    tips = transform.pixels(reader.keypoints(0)[0, 1, :, :2] * [ASL_W, ASL_H])
    # the strongly changed pixels are the skeleton: they all lie near the drawn hand
    assert changed.sum() > 200
    assert xs.min() >= tips[:, 0].min() - 15 and xs.max() <= tips[:, 0].max() + 15
    assert ys.min() >= tips[:, 1].min() - 15 and ys.max() <= tips[:, 1].max() + 15


def test_a_failing_run_keeps_the_live_dataset(tmp_path):
    root = make_dataset(tmp_path / "ds")
    run_render_overlay(RenderOverlayConfig(dataset=root, quiet=True))
    ds = Dataset.open(root)
    broken = ds.video_path("ep1", "observation.images.rgb")
    broken.write_bytes(broken.read_bytes()[:200])  # the stored RGB video of episode 1 is now unreadable
    with pytest.raises(SkelpipeError):
        run_render_overlay(RenderOverlayConfig(dataset=root, style="bold", quiet=True))
    reader = DatasetReader(root)
    assert [reader.episode_meta(ep)["overlay"]["style"] for ep in range(2)] == ["default", "default"]
    assert_overlay_correct(root)  # the live pack is the complete earlier one
