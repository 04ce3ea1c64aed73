# AntBLT-P: pybullet task, observation 17, action 8, 1000 steps
name: AntBLT-P
options: {}
