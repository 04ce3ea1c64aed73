# @package _global_
# MuJoCo locomotion (gymnasium v5): the same budget as the PyBullet tasks.
frames:
  total: 1500000
  init_random: 10000
  per_batch: 1000
eval:
  every_frames: 10000
  episodes: 5
checkpoint:
  every_frames: 50000
