"""``predict``: V -> K -> A at one frame, decoded, de-normalised, logged to Rerun beside the
ground truth (skelwam_model/inference/predict.py, skelpipe/stages/predict.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rerun.chunk import RrdReader

from skelpipe.dataset import DatasetReader
from skelpipe.errors import BadConfig
from skelpipe.stages.predict import PredictConfig, run_predict
from skelpipe.video import probe

FRAME = 10


@pytest.fixture(scope="module")
def prediction(joint_run, datasets, tmp_path_factory):
    out = tmp_path_factory.mktemp("pred") / "p.rrd"
    return run_predict(PredictConfig(joint_run.run, datasets["robot"], 0, FRAME, out, quiet=True))


def test_prediction_shapes_and_units(prediction, datasets, joint_run):
    reader = DatasetReader(datasets["robot"])
    p = prediction
    assert p.keypoints.shape == (13, 2, 21, 4) and p.keypoints.dtype == np.float32
    assert p.keypoint_frames.tolist() == list(range(FRAME, FRAME + 73, 6))
    assert p.actions.shape == (73, 42) and p.action_frames.tolist() == list(range(FRAME, FRAME + 73))
    assert p.action_names == tuple(reader.info["features"]["action"]["names"])
    assert p.video.shape == (13, 64, 64, 3) and p.video.dtype == np.uint8
    # frame 0 is the observed anchor, in the dataset's units (u, v fractions; d metres)
    assert np.array_equal(p.keypoints[0], reader.keypoints(0)[FRAME])
    valid = p.keypoints[..., 3] > 0.5
    assert set(np.unique(p.keypoints[..., 3])) <= {0.0, 1.0} and not p.keypoints[~valid].any()
    stats = json.loads((joint_run.run / "keypoint_stats.json").read_text())
    mean_d, std_d = stats["mean"][2], stats["std"][2]
    assert np.all(np.abs(p.keypoints[1:][valid[1:]][:, 2] - mean_d) < 10 * std_d)   # metres, not z-scores
    # actions de-normalised: near the dataset's own values in metres / radians, not z-scores
    norm = json.loads((joint_run.run / "action_stats.json").read_text())
    z = (p.actions - np.array(norm["mean"])) / np.array(norm["std"])
    assert np.all(np.abs(z) < 10)
    gt = reader.column(0, "action")[FRAME:FRAME + 73]
    assert np.array_equal(p.gt_actions[:len(gt)], gt)


def test_prediction_files_and_rerun_log(prediction):
    files = prediction.files
    data = np.load(files["npz"])
    assert np.array_equal(data["keypoints"], prediction.keypoints)
    assert np.array_equal(data["actions"], prediction.actions)
    summary = json.loads(files["json"].read_text())
    assert summary["actions"]["names"] == list(prediction.action_names)
    assert summary["keypoints"]["units"][2] == "m"
    info = probe(files["video"])
    assert (info.width, info.height) == (64, 64) and info.num_frames == 13
    # the predicted skeleton is logged on the camera image at each predicted frame, in pixels
    pred2d = {}
    entities = set()
    for chunk in RrdReader(files["rrd"]).stream().to_chunks():
        entities.add(chunk.entity_path)
        if chunk.entity_path == "/world/camera/image/pred/skeleton" and not chunk.is_static:
            batch = chunk.to_record_batch()
            for f, pos in zip(batch.column("frame_index").to_pylist(), batch.column("Points2D:positions")):
                pred2d[f] = np.array([list(q) for q in pos.values.to_pylist()])
    assert {"/overlay/pred", "/overlay/gt", "/series/action/pred", "/series/action/gt",
            "/world/camera/image/gt/skeleton"} <= entities
    assert sorted(pred2d) == prediction.keypoint_frames.tolist()
    kp = prediction.keypoints[3]
    w, h = 480, 360                                                      # the stored RGB frame size
    expected = np.stack([kp[..., 0] * w, kp[..., 1] * h], -1)[kp[..., 3] > 0.5]
    assert np.allclose(pred2d[int(prediction.keypoint_frames[3])], expected, atol=1e-3)


def test_cotrained_run_predicts_on_a_human_episode_near_its_end(cotrain_run, datasets, tmp_path):
    from skelwam_model.data.timebase import control_length
    reader = DatasetReader(datasets["human"])                  # 25 fps: predicted at 30 Hz control steps
    last = control_length(int(reader.episodes[0]["length"]), reader.fps, 30) - 1
    p = run_predict(PredictConfig(cotrain_run.run, datasets["human"], 0, last - 7, tmp_path / "h.rrd", quiet=True))
    assert p.gt_keypoint_valid.tolist() == [True, True] + [False] * 11
    assert p.gt_actions is None and p.actions.shape == (73, 42)


def test_out_of_range_requests_are_config_errors(joint_run, datasets, tmp_path):
    with pytest.raises(BadConfig, match="episode"):
        run_predict(PredictConfig(joint_run.run, datasets["robot"], 3, 0, tmp_path / "x.rrd", quiet=True))
    with pytest.raises(BadConfig, match="frame"):
        run_predict(PredictConfig(joint_run.run, datasets["robot"], 0, 10_000, tmp_path / "x.rrd", quiet=True))
