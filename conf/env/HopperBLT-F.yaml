# HopperBLT-F: pybullet task, observation 15, action 3, 1000 steps
name: HopperBLT-F
options: {}
