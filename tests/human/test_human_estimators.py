"""The estimator registry (built-ins, entry-point plug-ins) and the replay estimator's file formats."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from human_helpers import INTR, detections_from_truth, two_hand_motion

from skelpipe.errors import BadConfig, BadInput
from skelpipe.human.estimators import (
    ENTRY_POINT_GROUP,
    EstimatorOptions,
    HandEstimator,
    available_estimators,
    create_estimator,
)
from skelpipe.human.estimators.replay import load_detections, save_detections


@pytest.fixture()
def detections():
    return detections_from_truth(two_hand_motion(6), INTR)


def test_builtins_are_registered():
    names = available_estimators()
    assert {"mediapipe", "replay", "wilor"} <= set(names)
    with pytest.raises(BadConfig, match="unknown 'nope'"):
        create_estimator("nope", EstimatorOptions(), Path("clip.mp4"))


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_replay_round_trip(tmp_path, detections, suffix):
    detections[3] = []  # a frame without hands
    path = save_detections(tmp_path / f"clip.detections{suffix}", detections, image_size=(320, 240))
    est = create_estimator("replay", EstimatorOptions(), tmp_path / "clip.mp4")  # found beside the clip
    assert isinstance(est, HandEstimator)
    frame = np.zeros((240, 320, 3), dtype=np.uint8)
    for i, dets in enumerate(detections):
        got = est.detect(frame, i, i / 30)
        assert len(got) == len(dets)
        for a, b in zip(sorted(got, key=lambda d: d.handedness), sorted(dets, key=lambda d: d.handedness)):
            assert a.handedness == b.handedness and a.score == pytest.approx(b.score)
            np.testing.assert_allclose(a.pixels, b.pixels)
            np.testing.assert_allclose(a.joints_rel, b.joints_rel)
    assert est.describe()["sha256"] and path.is_file()
    with pytest.raises(BadInput, match="320x240"):
        est.detect(np.zeros((100, 100, 3), dtype=np.uint8), 0, 0.0)


def test_replay_file_errors(tmp_path, detections):
    clip = tmp_path / "clip.mp4"
    with pytest.raises(BadInput, match="no replay detections"):
        create_estimator("replay", EstimatorOptions(), clip)
    bad = tmp_path / "bad.json"
    bad.write_text("{\"frames\": []}")
    with pytest.raises(BadInput, match="not a detections file"):
        create_estimator("replay", EstimatorOptions(detections=bad), clip)
    broken = tmp_path / "broken.json"
    obj = json.loads(save_detections(tmp_path / "ok.json", detections).read_text())
    obj["frames"][0]["hands"][0]["keypoints_px"] = [[1, 2]] * 20  # 20 keypoints
    broken.write_text(json.dumps(obj))
    with pytest.raises(BadInput, match=r"frames\[0\] \(index 0\) hands\[0\]: cannot reshape"):
        load_detections(broken)


def test_entry_point_plugin(tmp_path, monkeypatch):
    """A third-party package registers an estimator through the `skelpipe.estimators` group."""
    (tmp_path / "my_hands.py").write_text(
        "import numpy as np\n"
        "from skelpipe.human.estimators import HandDetection\n"
        "class Fixed:\n"
        "    name = 'fixed'\n"
        "    def detect(self, frame, index, timestamp_s):\n"
        "        return [HandDetection(np.full((21, 2), index), np.arange(63).reshape(21, 3), 'left')]\n"
        "    def describe(self):\n"
        "        return {'name': 'fixed'}\n"
        "    def close(self):\n"
        "        pass\n"
        "def create(options, clip):\n"
        "    return Fixed()\n")
    dist = tmp_path / "my_hands-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-hands\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\nfixed = my_hands:create\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    infos = available_estimators()
    assert "fixed" in infos and infos["fixed"].source.startswith("entry point")
    est = create_estimator("fixed", EstimatorOptions(), tmp_path / "x.mp4")
    det = est.detect(np.zeros((4, 4, 3), np.uint8), 7, 0.0)[0]
    assert det.handedness == "left" and (det.pixels == 7).all()
    sys.modules.pop("my_hands", None)


def test_wilor_needs_local_weights(tmp_path):
    from skelpipe.human.estimators.wilor import REQUIRED_FILES, check_weights

    with pytest.raises(BadInput, match="nothing is downloaded"):
        check_weights(None)
    (tmp_path / "pretrained_models").mkdir()
    (tmp_path / "pretrained_models" / "detector.pt").write_bytes(b"x")
    with pytest.raises(BadInput, match="wilor_final.ckpt"):
        check_weights(tmp_path)
    for name in REQUIRED_FILES:
        (tmp_path / "pretrained_models" / name).write_bytes(b"x")
    assert check_weights(tmp_path) == tmp_path


def test_wilor_runs_where_installed(shared_data):
    pytest.importorskip("wilor_mini", reason="WiLoR-mini is not installed")
    import os

    weights = os.environ.get("SKELPIPE_WILOR_WEIGHTS")
    if not weights:
        pytest.skip("set SKELPIPE_WILOR_WEIGHTS to a WiLoR-mini weights folder")
    import cv2

    image = cv2.cvtColor(cv2.imread(str(shared_data / "human" / "hamer" / "test5.jpg")), cv2.COLOR_BGR2RGB)
    est = create_estimator("wilor", EstimatorOptions(model=Path(weights)), None)
    dets = est.detect(image, 0, 0.0)
    assert {d.handedness for d in dets} == {"left", "right"}
