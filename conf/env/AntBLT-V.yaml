# AntBLT-V: pybullet task, observation 11, action 8, 1000 steps
name: AntBLT-V
options: {}
