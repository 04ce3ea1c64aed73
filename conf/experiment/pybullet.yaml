# @package _global_
# PyBullet locomotion (paper section 4.2): the budget (1.5M frames) and sizes come with the
# env (conf/task_family/locomotion.yaml); this preset sets the evaluation and checkpoints.
eval:
  every_frames: 10000
  episodes: 5
checkpoint:
  every_frames: 50000
