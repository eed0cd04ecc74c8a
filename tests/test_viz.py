"""``skelpipe view`` writes an .rrd whose skeleton points read back equal to the dataset's."""

import numpy as np
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from skelpipe.cli import app
from skelpipe.dataset import DatasetReader
from skelpipe.dataset.synthetic import INTRINSICS, SyntheticEpisode, write_synthetic


def read_points(path, entity, column):
    rows = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        frames = batch.column("frame_index").to_pylist()
        for f, pos in zip(frames, batch.column(column)):
            rows[f] = np.array([list(p) for p in pos.values.to_pylist()]) if pos.is_valid else np.zeros((0, 2))
    return rows


def test_view_rrd_skeleton_points_read_back_equal(tmp_path):
    root = tmp_path / "d"
    write_synthetic(root, [SyntheticEpisode(6, 0), SyntheticEpisode(5, 3)])
    out = tmp_path / "ep1.rrd"
    result = CliRunner().invoke(app, ["view", str(root), "--episode", "1", "-o", str(out)])
    assert result.exit_code == 0, result.output
    kp = DatasetReader(root).keypoints(1)
    pts2d = read_points(out, "/world/camera/image/skeleton", "Points2D:positions")
    pts3d = read_points(out, "/world/camera/keypoints", "Points3D:positions")
    assert sorted(pts2d) == list(range(5))
    for t in range(5):
        valid = kp[t, ..., 3] > 0.5
        expected = np.stack([kp[t, ..., 0] * 64, kp[t, ..., 1] * 48], -1)[valid]
        assert np.allclose(pts2d[t], expected, atol=1e-4)
        # 3-D points are the camera-frame keypoints: they reproject onto the 2-D ones at depth d
        assert np.allclose(pts3d[t][:, 2], kp[t, ..., 2][valid], atol=1e-5)
        assert np.allclose(INTRINSICS.project(pts3d[t])[:, :2], expected, atol=1e-3)
    entities = {c.entity_path for c in RrdReader(out).stream().to_chunks()}
    assert {"/world/camera/image/rgb", "/series/observation.state", "/world/camera/image"} <= entities
