# HopperBLT-P: pybullet task, observation 9, action 3, 1000 steps
name: HopperBLT-P
options: {}
