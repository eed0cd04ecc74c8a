"""Robot recordings -> synchronised joint states, hand keypoints and actions.

bags (readers behind one interface), sync (camera clock, interpolation, TF), embodiment (the YAML
config), kinematics + rig (batched FK), keypoint_map, actions, images, convert (the streaming
converter), synth (synthetic bags for tests, demo and benchmark).
"""
