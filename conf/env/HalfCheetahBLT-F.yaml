# HalfCheetahBLT-F: pybullet task, observation 26, action 6, 1000 steps
name: HalfCheetahBLT-F
options: {}
