"""``skelpipe train-vae``: train the tiny video VAE on datasets' overlay (and RGB) frames.

The training lives in :mod:`skelwam_model.training.vae_train`; this stage adds the progress bar
and prints the held-out reconstruction PSNR of the trained and the seeded VAE.
"""

from __future__ import annotations

from skelwam_model.training.vae_train import VAETrainConfig, VAETrainResult, train_vae

from ..progress import echo, progress_bar

__all__ = ["VAETrainConfig", "VAETrainResult", "run_train_vae"]


def run_train_vae(cfg: VAETrainConfig) -> VAETrainResult:
    with progress_bar(cfg.quiet) as bar:
        tasks = []                             # added at the first step: input errors print alone

        def progress(step: int, loss: float) -> None:
            if not tasks:
                tasks.append(bar.add_task("train-vae", total=cfg.steps))
            bar.update(tasks[0], completed=step, description=f"train-vae loss {loss:.4f}")

        result = train_vae(cfg, progress=progress)
    p = result.psnr_db
    echo(f"{result.out}: held-out reconstruction PSNR {p['trained']:.2f} dB (seeded VAE {p['seeded']:.2f} dB) "
         f"over {len(result.heldout)} held-out episode videos; use it with --vae {result.out}", cfg.quiet)
    return result
