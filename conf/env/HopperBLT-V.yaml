# HopperBLT-V: pybullet task, observation 6, action 3, 1000 steps
defaults:
  - /task_family: locomotion   # gamma, sizes, batch, budget of this family
  - _self_
name: HopperBLT-V
options: {}
