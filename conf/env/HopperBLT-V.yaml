# HopperBLT-V: pybullet task, observation 6, action 3, 1000 steps
name: HopperBLT-V
options: {}
