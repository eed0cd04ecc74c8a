"""``skelpipe view`` writes an .rrd whose skeleton points read back equal to the dataset's."""

import numpy as np
import pytest
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from skelpipe.cli import app
from skelpipe.dataset import DatasetReader
from skelpipe.synthetic import INTRINSICS, SyntheticEpisode, write_synthetic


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


def _static_archetypes(path, entity):
    names = set()
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path == entity and chunk.is_static:
            names |= set(chunk.to_record_batch().schema.names)
    return names


def test_robot_rrd_context_above_3d_points_and_undistorted_2d_agrees(stage_datasets, tmp_path):
    """The AnnotationContext sits above both point sets; the 3-D points projected by the (undistorted)
    Pinhole land on skeleton_undistorted, and the raw skeleton matches the stored keypoints."""
    root = stage_datasets["robot"]
    out = tmp_path / "robot.rrd"
    result = CliRunner().invoke(app, ["view", str(root), "-e", "0", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert any("AnnotationContext" in n for n in _static_archetypes(out, "/world/camera"))
    reader = DatasetReader(root)
    intr = reader.intrinsics(0)
    assert any(intr.dist)  # the demo camera has lens distortion
    kp = reader.keypoints(0)
    raw = read_points(out, "/world/camera/image/skeleton", "Points2D:positions")
    und = read_points(out, "/world/camera/image/skeleton_undistorted", "Points2D:positions")
    pts3d = read_points(out, "/world/camera/keypoints", "Points3D:positions")
    worst_raw_vs_pinhole = 0.0
    for t in range(0, len(kp), 10):
        valid = kp[t, ..., 3] > 0.5
        assert np.allclose(raw[t], np.stack([kp[t, ..., 0] * intr.width, kp[t, ..., 1] * intr.height], -1)[valid],
                           atol=1e-3)
        pin = (intr.K @ pts3d[t].T).T
        pin = pin[:, :2] / pin[:, 2:3]
        assert np.allclose(und[t], pin, atol=1e-3)
        assert np.allclose(intr.project(pts3d[t])[:, :2], raw[t], atol=1e-3)  # with distortion: the raw ones
        worst_raw_vs_pinhole = max(worst_raw_vs_pinhole, np.abs(und[t] - raw[t]).max())
    assert worst_raw_vs_pinhole > 0.1  # the two differ: they are not the same layer twice


def test_view_without_display_says_what_to_do(tmp_path, monkeypatch):
    root = tmp_path / "d"
    write_synthetic(root, [SyntheticEpisode(4, 0)])
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = CliRunner().invoke(app, ["view", str(root)])
    assert result.exit_code == 2
    lines = [l for l in result.output.splitlines() if l.strip()]
    assert len(lines) == 1 and "-o out.rrd" in lines[0] and "--web" in lines[0]


def test_view_warns_without_skelpipe_metadata(tmp_path):
    import shutil

    root = tmp_path / "d"
    write_synthetic(root, [SyntheticEpisode(4, 0)])
    plain = tmp_path / "plain"
    shutil.copytree(root, plain, symlinks=False, ignore=shutil.ignore_patterns(".skelpipe"))
    (plain / "meta" / "skelpipe.json").unlink()
    result = CliRunner().invoke(app, ["view", str(plain), "-o", str(tmp_path / "p.rrd")])
    assert result.exit_code == 0, result.output
    assert "skelpipe.json" in result.output and "60 deg" in result.output
    assert (tmp_path / "p.rrd").stat().st_size > 0


def _serve_web(root, env):
    """``skelpipe view ROOT --web`` in a real subprocess; returns it, its port and its address
    line once it printed the address (read line by line: no sleeps; any other stderr is drained
    by a thread so the child can never block on a full pipe)."""
    import socket
    import subprocess
    import sys
    import threading

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "skelpipe.cli", "view", str(root), "--web", "--web-port", str(port)],
                            stderr=subprocess.PIPE, text=True, env=env)
    ready, rest = "", []
    for line in proc.stderr:
        if "web viewer" in line:
            ready = line
            break
        rest.append(line)
    threading.Thread(target=lambda: rest.extend(proc.stderr), daemon=True).start()
    return proc, port, ready, rest


@pytest.mark.parametrize("fetch", [True, False], ids=["fetch-then-ctrl-c", "ctrl-c-at-once"])
def test_view_web_serves_the_viewer(tmp_path, fetch):
    """``skelpipe view --web`` serves Rerun's web viewer on a local port (a real subprocess), and
    Ctrl-C, its normal end, exits 0, also when it arrives the moment the address is printed (it
    used to escape as KeyboardInterrupt there: exit 130 under load)."""
    import os
    import signal
    import urllib.request

    root = tmp_path / "d"
    write_synthetic(root, [SyntheticEpisode(4, 0)])
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc, port, ready, rest = _serve_web(root, env)
    try:
        assert f"http://localhost:{port}/?url=rerun+http://" in ready, "".join(rest)
        if fetch:
            page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=30).read().decode()
            assert "<html" in page.lower()
    finally:
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=60)
    assert rc == 0, "".join(rest)
