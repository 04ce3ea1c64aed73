# HalfCheetahDir-F: meta task, observation 22, action 6, 400 steps
defaults:
  - /task_family: cheetah_dir   # gamma, sizes, batch, budget of this family
  - _self_
name: HalfCheetahDir-F
options: {}
