# LSTM context encoder via TorchRL's LSTMModule: the recurrent model-free baseline (same heads).
# Every other key and its default: base_encoder (EncoderConfig, torchrl_gruode/training/schema.py).
defaults:
  - base_encoder
  - _self_

name: lstm
core: lstm
