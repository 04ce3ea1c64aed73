# @package _global_
# PyBullet locomotion (paper section 4.2): 1.5M frames.
frames:
  total: 1500000
  init_random: 10000
  per_batch: 1000
eval:
  every_frames: 10000
  episodes: 5
checkpoint:
  every_frames: 50000
