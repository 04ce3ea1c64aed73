# TD3 (paper Table 3): exploration noise 0.1, target noise 0.2 clipped at 0.5, actor delay 2.
# The keys and defaults: TD3Config in torchrl_gruode/training/schema.py.
defaults:
  - base_td3
  - _self_
