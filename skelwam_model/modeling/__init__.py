"""The network: config and presets, blocks, the three experts, the MoT, the Action Expert,
flow matching, attention masks and RoPE."""
