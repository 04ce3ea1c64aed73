# Hopper-P: mujoco task, observation 5, action 3, 1000 steps
defaults:
  - /task_family: locomotion   # gamma, sizes, batch, budget of this family
  - _self_
name: Hopper-P
options: {}
