# Hopper-F: mujoco task, observation 11, action 3, 1000 steps
defaults:
  - /task_family: locomotion   # gamma, sizes, batch, budget of this family
  - _self_
name: Hopper-F
options: {}
