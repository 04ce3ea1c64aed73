# WalkerBLT-V: pybullet task, observation 9, action 6, 1000 steps
defaults:
  - /task_family: locomotion   # gamma, sizes, batch, budget of this family
  - _self_
name: WalkerBLT-V
options: {}
