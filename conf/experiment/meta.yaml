# @package _global_
# Meta-RL (SemiCircle, Wind, HalfCheetahDir): evaluation on the held-out tasks.
frames:
  total: 1000000
  init_random: 10000
  per_batch: 1200
eval:
  every_frames: 12000
  episodes: 20
checkpoint:
  every_frames: 60000
