# @package _global_
# Oracle: the full-observation (-F) task (an env option) with a memoryless encoder: the upper bound.
# Every other encoder key and its default: base_encoder (EncoderConfig, training/schema.py).
defaults:
  - base_encoder@encoder
  - _self_

encoder:
  name: oracle
  core: mlp
env:
  full_observation: true
