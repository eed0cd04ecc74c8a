"""The paper's real robot: 384x384 frames, stride 6, history 3, 42-D actions, 3/3/5 sampler
steps (the SkelWAMConfig defaults)."""
