# SAC (paper Table 3): automatic entropy tuning from alpha = 0.2, no actor delay.
# The keys and defaults: SACConfig in torchrl_gruode/training/schema.py.
defaults:
  - base_sac
  - _self_
