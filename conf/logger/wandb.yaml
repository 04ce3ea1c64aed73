# Weights & Biases, offline by default (no network needed); needs the `log` extra.
# Keys: offline, project (WandbLoggerConfig in torchrl_gruode/training/schema.py).
defaults:
  - base_wandb
  - _self_
