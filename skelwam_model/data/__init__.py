"""Training data from skelpipe datasets: clips, latent caches, the control-rate time base."""
