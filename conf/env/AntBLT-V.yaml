# AntBLT-V: pybullet task, observation 11, action 8, 1000 steps
defaults:
  - /task_family: locomotion   # gamma, sizes, batch, budget of this family
  - _self_
name: AntBLT-V
options: {}
