# Walker-P: mujoco task, observation 8, action 6, 1000 steps
defaults:
  - /task_family: locomotion   # gamma, sizes, batch, budget of this family
  - _self_
name: Walker-P
options: {}
