"""How Skel-WAM is trained: clips from skelpipe datasets, latent caches, the loop, checkpoints,
metrics and process topology."""
