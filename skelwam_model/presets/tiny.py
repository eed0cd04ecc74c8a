"""CPU tests: 64 px frames, 4x4 latents, 2 layers (S = 64)."""

clip = dict(image_size=(64, 64))
video = dict(latent_channels=4, dim=64, ffn_dim=256, num_heads=2, head_dim=32, num_layers=2, text_dim=32, text_len=8,
             freq_dim=32)
keypoint = dict(dim=96, ffn_dim=384)
action = dict(dim=64, ffn_dim=256, num_blocks=2, num_heads=2, freq_dim=32)
flow = dict(steps_video=2, steps_keypoint=2, steps_action=2)
