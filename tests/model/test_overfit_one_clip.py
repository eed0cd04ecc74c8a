"""A learning test: the tiny model, overfitted on one real clip, reproduces it when sampled.

The clip is a scripted FR3 + XHand demo of the transfer benchmark (``fr3_xhand_right``, 30 Hz,
480 x 480 camera): its keypoints are the ingest FK projection of the demo's joint states and
its actions the next states, exactly as ``ingest-robot`` makes them. After training on that one
clip, sampling it with the preset's own Euler steps from fresh noise must give back the acting
hand's keypoints to < 1 px (mean over the future frames, the 21 points and 4 noise draws) and
the arm's end-effector actions to < 1 mm. With the old 32-wide keypoint token this was
impossible at any training length: the noise in the 54 directions the head cannot reach passed
through the sampler (test_head_widths.py). Measured: 2000 steps 2.9 px / 0.4 mm, 4000 steps
0.7 px / 0.2 mm. This is a learning test, not a timing test (about 3 minutes on the CI box).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from skelpipe.bench.robot import WorldRobot
from skelpipe.bench.robot_demo import plan_robot_demo
from skelpipe.bench.rollout import RobotWorldEnv, fk_keypoints
from skelpipe.bench.script import Planner
from skelpipe.bench.world import default_rig, episode_rng, sample_scene
from skelpipe.dataset.stats import KeypointStats
from skelpipe.keypoints import normalise
from skelpipe.robot.embodiment import load_embodiment
from skelwam_model import SkelWAM, TrainMode
from skelwam_model.inference.sampler import Observation, sample
from skelwam_model.presets import load_preset

STEPS, LR, BATCH, DRAWS = 4000, 3e-3, 8, 4
ANCHOR = 60          # control step of the clip's first frame (the approach is under way)
RIGHT = 1            # hand index of the acting hand


@pytest.fixture(scope="module")
def clip_and_model():
    robot = WorldRobot(load_embodiment("fr3_xhand_right"))
    rig = default_rig()
    cfg = load_preset("tiny")
    hz = int(cfg.clip.control_hz)
    scene = sample_scene("pick_place", "workspace", episode_rng(0, "overfit"))
    demo = plan_robot_demo(robot, Planner(robot.hand, scene.block.size[0], hz), scene,
                           episode_rng(0, "overfit-start"))
    env = RobotWorldEnv(robot, rig, scene, "")
    kp = fk_keypoints(env.rig_model, rig, demo.rows)                  # (N, 2, 21, 4) u, v, d m, m
    actions = env.codec.encode(demo.rows[1:], env.rig_model)          # action t = state t + 1
    cfg = cfg.with_(action=replace(cfg.action, action_dim=actions.shape[1]))
    c = cfg.clip
    frames = ANCHOR + c.stride * np.arange(c.num_frames)
    history = ANCHOR - c.stride * np.arange(c.history, 0, -1)
    assert frames[-1] < len(kp) and history[0] >= 0
    stats = KeypointStats.from_points(kp[..., :3].reshape(-1, 3))
    mean, std = actions.mean(0), np.maximum(actions.std(0), 1e-3)
    target_actions = actions[ANCHOR:ANCHOR + c.action_len]
    g = torch.Generator().manual_seed(0)
    one = {"video_latents": torch.randn(1, *cfg.latent_shape, generator=g),
           "keypoints": torch.from_numpy(normalise(kp[frames], stats))[None],
           "keypoint_history": torch.from_numpy(normalise(kp[history], stats))[None],
           "text": torch.randn(1, cfg.video.text_len, cfg.video.text_dim, generator=g),
           "actions": torch.from_numpy(((target_actions - mean) / std).astype(np.float32))[None]}
    batch = {k: v.expand(BATCH, *v.shape[1:]).clone() for k, v in one.items()}

    torch.manual_seed(0)
    model = SkelWAM(cfg)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=LR, betas=(0.9, 0.95), weight_decay=0.0)
    warm = 50
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / warm) * 0.5 * (1 + math.cos(math.pi * s / STEPS)))
    for step in range(STEPS):
        loss = model.losses(batch, TrainMode.JOINT, torch.Generator().manual_seed(step)).total
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        sched.step()
        model.action_expert.copy_video_projection(model.mot.video.patch_embedding)
    model.eval()
    return dict(cfg=cfg, model=model, one=one, kp=kp[frames], stats=stats, mean=mean, std=std,
                actions=target_actions, rig=rig, ee=env.codec.offsets["right"])


@pytest.mark.slow
def test_sampling_the_overfitted_clip_gives_its_keypoints_and_actions_back(clip_and_model):
    x = clip_and_model
    one, cfg = x["one"], x["cfg"]
    obs = Observation(one["video_latents"][:, :, :1].expand(DRAWS, -1, -1, -1, -1),
                      one["keypoints"][:, 0].expand(DRAWS, -1, -1, -1),
                      one["keypoint_history"].expand(DRAWS, -1, -1, -1, -1), one["text"].expand(DRAWS, -1, -1))
    with torch.no_grad():
        pred = sample(x["model"], obs, generator=[torch.Generator().manual_seed(100 + i) for i in range(DRAWS)])
    stats = x["stats"]
    uv = pred.keypoints[:, 1:, RIGHT, :, :2].numpy() * np.asarray(stats.std[:2], np.float32) \
        + np.asarray(stats.mean[:2], np.float32)
    err_px = np.abs(uv - x["kp"][None, 1:, RIGHT, :, :2]) * [x["rig"].intrinsics.width, x["rig"].intrinsics.height]
    assert err_px[..., 0].mean() < 1.0 and err_px[..., 1].mean() < 1.0, err_px.mean(axis=(0, 1, 2))
    acts = pred.actions.numpy() * x["std"] + x["mean"]
    ee = slice(x["ee"], x["ee"] + 3)                                    # the hand root's x, y, z (m)
    err_mm = 1000 * np.linalg.norm(acts[..., ee] - x["actions"][None, :, ee], axis=-1)
    assert err_mm.mean() < 1.0, err_mm.mean()
    assert pred.keypoints.shape == (DRAWS, cfg.clip.num_frames, 2, 21, 4)
