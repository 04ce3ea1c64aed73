# HopperBLT-P: pybullet task, observation 9, action 3, 1000 steps
defaults:
  - /task_family: locomotion   # gamma, sizes, batch, budget of this family
  - _self_
name: HopperBLT-P
options: {}
