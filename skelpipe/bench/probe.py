"""Is the scene resolvable for the preset? A linear probe of the red block's position from anchor
latents.

``scenes`` workspace scenes are drawn from the probe's own seed, the robot is put at its rollout
start pose, and the frame goes through exactly what a policy sees: the bags' JPEG round trip,
the ``render-overlay`` drawing (overlay conditions) or the raw frame (rgb), the preset's resize
and the benchmark's VAE. A ridge regression (features standardised on the training scenes, the
intercept not penalised, the penalty chosen by 5-fold cross-validation) maps the flattened anchor
latent to the block's (x, y) in the rig base frame; the error is measured on held-out scenes and
set beside the baseline that predicts the training scenes' mean position.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from skelwam_model.presets import load_preset

PENALTIES = (0.1, 1.0, 10.0, 100.0)


def ridge_fit(x: np.ndarray, y: np.ndarray, penalty: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ridge regression of (N, k) targets on (N, F) features: returns (mean (F,), std (F,),
    weights (F + 1, k)); features standardised, the intercept (last row) not penalised."""
    mu, sd = x.mean(0), x.std(0) + 1e-6
    a = np.c_[(x - mu) / sd, np.ones(len(x))]
    reg = penalty * np.eye(a.shape[1])
    reg[-1, -1] = 0.0
    return mu, sd, np.linalg.solve(a.T @ a + reg, a.T @ y)


def ridge_predict(model: tuple[np.ndarray, np.ndarray, np.ndarray], x: np.ndarray) -> np.ndarray:
    mu, sd, w = model
    return np.c_[(x - mu) / sd, np.ones(len(x))] @ w


def probe_errors(x: np.ndarray, y: np.ndarray, train: int, folds: int = 5) -> dict:
    """Held-out error of the cross-validated ridge probe and of the mean baseline, metres.
    x: (N, F) latents; y: (N, 2) positions; the first ``train`` rows train, the rest test."""
    xt, yt = x[:train], y[:train]
    fold = np.arange(train) % folds
    cv = {}
    for lam in PENALTIES:
        errs = [np.linalg.norm(ridge_predict(ridge_fit(xt[fold != f], yt[fold != f], lam), xt[fold == f])
                               - yt[fold == f], axis=1).mean() for f in range(folds)]
        cv[lam] = float(np.mean(errs))
    lam = min(cv, key=cv.get)
    err = np.linalg.norm(ridge_predict(ridge_fit(xt, yt, lam), x[train:]) - y[train:], axis=1)
    base = np.linalg.norm(yt.mean(0) - y[train:], axis=1)
    return {"probe_m": float(err.mean()), "probe_p90_m": float(np.quantile(err, 0.9)),
            "mean_baseline_m": float(base.mean()), "penalty": lam, "train_scenes": int(train),
            "test_scenes": int(len(x) - train)}


def probe_block_position(vae_dir: Path, preset: str, embodiment: str, rig, overlay_size: int, scenes: int = 600,
                         seed: int = 7, features: tuple[str, ...] = ("overlay", "rgb")) -> dict:
    """{feature: probe_errors(...)} for the benchmark's VAE on ``scenes`` fresh workspace scenes
    (three quarters train, one quarter test), plus the block's size in the preset's frames (px)."""
    import torch

    from skelwam_model.weights.vae import frames_to_tensor, load_trained_vae, resize_frame

    from ..overlay import FrameTransform, OverlayStyle, draw_overlay
    from ..robot.embodiment import load_embodiment
    from .learned_policy import camera_frame
    from .robot import WorldRobot
    from .rollout import RobotWorldEnv, start_pose
    from .script import Planner
    from .world import WorldConfig, episode_rng, sample_scene

    mcfg = load_preset(preset)
    size = mcfg.clip.image_size
    vae = load_trained_vae(vae_dir, mcfg.video.latent_channels)
    robot = WorldRobot(load_embodiment(embodiment))
    planner = Planner(robot.hand, WorldConfig().block_size, 10)
    intr = rig.intrinsics
    tf = FrameTransform.create("resize", intr.width, intr.height, overlay_size, overlay_size)
    lat: dict[str, list[np.ndarray]] = {f: [] for f in features}
    pos, widths = [], []
    for i in range(scenes):
        scene = sample_scene("pick_place", "workspace", episode_rng(seed, "probe-scene", i))
        env = RobotWorldEnv(robot, rig, scene, "", overlay_size=overlay_size)
        obs = env.reset(start_pose(planner, scene, episode_rng(seed, "probe-start", i)))
        rgb = camera_frame(obs.rgb)
        for f in features:
            img = (draw_overlay(tf.image(rgb), tf.keypoints(obs.keypoints), tf.intrinsics(intr), OverlayStyle())
                   if f == "overlay" else rgb)
            with torch.no_grad():
                lat[f].append(vae.encode(frames_to_tensor(resize_frame(img, size)[None])).flatten().numpy())
        pos.append(scene.block.centre[:2])
        c = np.asarray(scene.block.centre)
        widths.append(intr.fx * scene.block.size[0] / float((rig.T_camera_base @ np.r_[c, 1.0])[2]))
    y = np.asarray(pos)
    train = (3 * scenes) // 4
    out = {f: probe_errors(np.asarray(v), y, train) for f, v in lat.items()}
    out["block_px_in_preset_frames"] = float(np.mean(widths) * size[1] / intr.width)
    return out


__all__ = ["ridge_fit", "ridge_predict", "probe_errors", "probe_block_position"]
