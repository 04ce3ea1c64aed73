# AntBLT-F: pybullet task, observation 28, action 8, 1000 steps
name: AntBLT-F
options: {}
