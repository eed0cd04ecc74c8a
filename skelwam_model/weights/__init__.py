"""Weights in and out: Wan2.2 DiT / VAE and text encoders, init interpolation, checkpoints."""
