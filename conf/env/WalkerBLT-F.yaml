# WalkerBLT-F: pybullet task, observation 22, action 6, 1000 steps
name: WalkerBLT-F
options: {}
