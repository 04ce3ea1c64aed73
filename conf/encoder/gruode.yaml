# GRU-ODE context encoder (the paper's method): GRU cell, then an ODE solve over dt.
# Every other key and its default: base_encoder (EncoderConfig, torchrl_gruode/training/schema.py).
defaults:
  - base_encoder
  - _self_

name: gruode
core: gruode
steps: 3               # Euler sub-steps of dt / 3 per interval, as the code the paper runs
