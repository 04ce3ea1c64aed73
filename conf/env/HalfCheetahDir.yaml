# HalfCheetahDir: meta task, observation 21 (17, torso position, rollout flag), action 6, 400 steps
defaults:
  - /task_family: cheetah_dir   # gamma, sizes, batch, budget of this family
  - _self_
name: HalfCheetahDir
options: {}
