# Walker-V: mujoco task, observation 9, action 6, 1000 steps
defaults:
  - /task_family: locomotion   # gamma, sizes, batch, budget of this family
  - _self_
name: Walker-V
options: {}
