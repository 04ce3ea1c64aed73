# @package _global_
# MuJoCo locomotion (gymnasium v5): the budget and sizes of the PyBullet tasks come with the
# env (conf/task_family/locomotion.yaml); this preset sets the evaluation and checkpoints.
eval:
  every_frames: 10000
  episodes: 5
checkpoint:
  every_frames: 50000
