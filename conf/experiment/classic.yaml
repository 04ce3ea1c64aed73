# @package _global_
# Classic control (Pendulum, CartPole): ~50k frames as the code the paper follows.
frames:
  total: 50000
  init_random: 5000
eval:
  every_frames: 5000
  episodes: 5
checkpoint:
  every_frames: 10000
