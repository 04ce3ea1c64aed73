# @package _global_
# TD3-FPOW baseline: the last 3 observations stacked (an env option), no recurrence.
# Every other encoder key and its default: base_encoder (EncoderConfig, training/schema.py).
defaults:
  - base_encoder@encoder
  - _self_

encoder:
  name: framestack
  core: mlp
env:
  frame_stack: 3       # TD3-FPOW: the last 3 observations
