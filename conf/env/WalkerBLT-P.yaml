# WalkerBLT-P: pybullet task, observation 13, action 6, 1000 steps
defaults:
  - /task_family: locomotion   # gamma, sizes, batch, budget of this family
  - _self_
name: WalkerBLT-P
options: {}
