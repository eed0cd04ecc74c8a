"""How a trained Skel-WAM is used: the cached sampler and prediction on dataset episodes."""
