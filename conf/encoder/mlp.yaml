# Memoryless encoder (Linear+ReLU of the current inputs): the Markovian baseline (same heads).
# Every other key and its default: base_encoder (EncoderConfig, torchrl_gruode/training/schema.py).
defaults:
  - base_encoder
  - _self_

name: mlp
core: mlp
