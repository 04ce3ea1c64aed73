# WalkerBLT-F: pybullet task, observation 22, action 6, 1000 steps
defaults:
  - /task_family: locomotion   # gamma, sizes, batch, budget of this family
  - _self_
name: WalkerBLT-F
options: {}
