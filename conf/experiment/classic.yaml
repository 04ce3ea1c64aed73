# @package _global_
# Classic control (Pendulum, CartPole) at the settings of the code the paper runs: those
# come with the env (conf/task_family/pendulum.yaml, cartpole.yaml); this preset only sets
# the evaluation and checkpoint cadence.
eval:
  every_frames: 5000
  episodes: 5
checkpoint:
  every_frames: 10000
