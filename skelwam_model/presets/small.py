"""A mid-size CPU preset for benchmarks: 128 px frames, 8x8 latents, 4 layers (S = 160)."""

clip = dict(image_size=(128, 128))
video = dict(latent_channels=16, dim=256, ffn_dim=1024, num_heads=4, head_dim=64, num_layers=4, text_dim=64,
             text_len=16, freq_dim=64)
keypoint = dict(dim=128, ffn_dim=512)
action = dict(dim=128, ffn_dim=512, num_blocks=2, num_heads=4, freq_dim=64)
flow = dict(steps_video=2, steps_keypoint=2, steps_action=2)
