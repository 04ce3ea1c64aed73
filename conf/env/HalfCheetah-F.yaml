# HalfCheetah-F: mujoco task, observation 17, action 6, 1000 steps
name: HalfCheetah-F
options: {}
