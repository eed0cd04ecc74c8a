"""The tiny model at 128 px frames with 8-channel 8x8 latents (S = 160): the transfer benchmark's
preset, where a 4.5 cm block must be found to about a centimetre. Its Action Expert sees 2
keypoint frames past each step (docs/model.md, "keypoint look-ahead")."""

base = "tiny"
clip = dict(image_size=(128, 128))
video = dict(latent_channels=8)
action = dict(keypoint_lookahead=2)
