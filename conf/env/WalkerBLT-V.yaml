# WalkerBLT-V: pybullet task, observation 9, action 6, 1000 steps
name: WalkerBLT-V
options: {}
