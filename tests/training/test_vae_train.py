"""``train-vae``: the tiny VAE trained on overlay frames reconstructs held-out episodes clearly
better than the seeded one, and ``--vae VAE_DIR`` carries it into the caches and the run
(skelwam_model/training/vae_train.py, skelpipe/stages/train_vae.py)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from skelpipe.dataset import OVERLAY_FEATURE, DatasetReader
from skelpipe.dataset.schema import RGB_FEATURE
from skelwam_model.data.cache import EncoderSpec, build_vae, state_dict_digest
from skelwam_model.training.vae_train import (
    VAETrainConfig,
    iter_windows,
    psnr_db,
    split_streams,
    train_vae,
)
from skelwam_model.weights.vae import TinyVideoVAE, frames_to_tensor, load_trained_vae, resize_frame, tensor_to_frames


@pytest.fixture(scope="module")
def trained_vae(robot_split, tmp_path_factory):
    out = tmp_path_factory.mktemp("vae") / "vae"
    cfg = VAETrainConfig((robot_split["train"],), out, features=(OVERLAY_FEATURE,), heldout=(robot_split["heldout"],),
                         steps=100, batch_size=4, lr=5e-3, quiet=True)
    return train_vae(cfg)


def test_psnr_and_windows_are_what_they_say():
    assert psnr_db(0.0, 10) == float("inf")
    assert psnr_db(255.0 ** 2 * 4, 4) == 0.0                     # MSE = peak^2
    assert np.isclose(psnr_db(1.0 * 100, 100), 20 * np.log10(255))
    frames = (np.full((2, 2, 3), i, np.uint8) for i in range(30))
    windows = list(iter_windows(frames, stride=3, every=4))
    assert [w[:, 0, 0, 0].tolist() for w in windows] == [[a + 3 * j for j in range(5)] for a in (0, 4, 8, 12, 16)]


def test_default_split_holds_out_the_last_episode(robot_split, tmp_path):
    train, held = split_streams(VAETrainConfig((robot_split["train"],), tmp_path))
    assert [(s.episode, s.feature) for s in held] == [(1, OVERLAY_FEATURE), (1, RGB_FEATURE)]
    assert [(s.episode, s.feature) for s in train] == [(0, OVERLAY_FEATURE), (0, RGB_FEATURE)]


def test_trained_vae_reconstructs_heldout_overlay_frames_better_than_the_seeded_one(trained_vae, robot_split):
    info = json.loads((trained_vae.out / "vae.json").read_text())
    heldout = robot_split["heldout"]
    assert info["heldout"] == [{"dataset": str(heldout.resolve()), "episode": 0, "feature": OVERLAY_FEATURE}]
    assert info["psnr_db"] == json.loads(json.dumps(trained_vae.psnr_db))
    assert trained_vae.psnr_db["trained"] > 18.0
    assert trained_vae.psnr_db["trained"] > trained_vae.psnr_db["seeded"] + 4.0
    # recompute on the first held-out window with plain numpy: the numbers are PSNRs of that episode
    reader = DatasetReader(heldout)
    frames = [resize_frame(f, (64, 64)) for f in reader.iter_video(0, OVERLAY_FEATURE, 0, 25)][::6]
    x = frames_to_tensor(np.stack(frames))
    psnr = {}
    for name, vae in (("trained", load_trained_vae(trained_vae.out, 4)), ("seeded", TinyVideoVAE.seeded(4))):
        with torch.no_grad():
            recon = tensor_to_frames(vae.decode(vae.encode(x))).astype(np.float64)
        psnr[name] = 10 * np.log10(255.0 ** 2 / np.mean((recon - np.stack(frames)) ** 2))
    assert psnr["trained"] > psnr["seeded"] + 4.0
    assert psnr["seeded"] < 16.0                                   # the seeded decode is near flat grey


def test_vae_dir_reaches_the_cache_key_and_the_run(trained_vae, robot_split, tmp_path):
    from skelwam_model.inference.predict import load_vae
    from skelwam_model.training.train import TrainConfig, train

    vae, vae_id = build_vae(EncoderSpec(vae=str(trained_vae.out)), 4)
    assert vae_id == "tiny:" + state_dict_digest(load_trained_vae(trained_vae.out, 4))
    assert vae_id != build_vae(EncoderSpec(), 4)[1]
    run = tmp_path / "run"
    train(TrainConfig(robot=(robot_split["train"],), out=run, steps=2, batch_size=2, checkpoint_every=2, quiet=True,
                      encoders=EncoderSpec(vae=str(trained_vae.out)), cache_dir=tmp_path / "cache"))
    info = json.loads((run / "run.json").read_text())
    assert info["config"]["encoders"]["vae"] == str(trained_vae.out)     # path
    assert info["encoders"]["vae"] == vae_id                             # weights hash
    assert state_dict_digest(load_vae(run, info)) == vae_id.split(":", 1)[1]
    cached = sorted(p.name for p in (tmp_path / "cache").rglob("latents/*.safetensors"))
    assert len(cached) == 2                                              # one file per episode
    # the cached latents are the trained VAE's, not the seeded one's
    from safetensors.torch import load_file
    z = load_file(str(next((tmp_path / "cache").rglob("latents/*.safetensors"))))["latents"]
    assert 0.2 < float(z.std()) < 5.0


def test_train_vae_cli_refuses_a_dataset_without_heldout_episodes(datasets, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "skelpipe.cli", "train-vae", str(datasets["robot"]), "--out",
                           str(tmp_path / "v"), "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "no held-out episodes" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "v").exists()
