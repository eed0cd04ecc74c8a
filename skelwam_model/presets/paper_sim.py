"""The paper's simulation: stride 3, history 4, 38-D actions, 10/10/5 sampler steps."""

clip = dict(history=4, stride=3)
action = dict(action_dim=38)
flow = dict(steps_video=10, steps_keypoint=10, steps_action=5)
