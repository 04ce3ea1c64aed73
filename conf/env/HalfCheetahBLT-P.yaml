# HalfCheetahBLT-P: pybullet task, observation 17, action 6, 1000 steps
name: HalfCheetahBLT-P
options: {}
