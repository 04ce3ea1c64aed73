# @package _global_
# Irregular observation times (paper section 4.4): the encoder reads the env's dt. Budgets
# and sizes come with the env's task family (Pendulum, CartPole).
encoder:
  use_env_dt: true
