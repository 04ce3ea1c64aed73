# GRU context encoder via TorchRL's GRUModule: the recurrent model-free baseline (same heads).
# Every other key and its default: base_encoder (EncoderConfig, torchrl_gruode/training/schema.py).
defaults:
  - base_encoder
  - _self_

name: gru
core: gru
