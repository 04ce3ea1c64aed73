# WalkerBLT-P: pybullet task, observation 13, action 6, 1000 steps
name: WalkerBLT-P
options: {}
