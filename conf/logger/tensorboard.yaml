# TensorBoard; needs the `log` extra: pip install -e ".[log]"
defaults:
  - base_tensorboard
  - _self_
