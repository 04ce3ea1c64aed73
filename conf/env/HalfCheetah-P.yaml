# HalfCheetah-P: mujoco task, observation 8, action 6, 1000 steps
name: HalfCheetah-P
options: {}
