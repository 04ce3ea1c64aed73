# @package _global_
# Irregular observation times (paper section 4.4): the encoder reads the env's dt.
frames:
  total: 50000
  init_random: 5000
encoder:
  use_env_dt: true
