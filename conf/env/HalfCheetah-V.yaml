# HalfCheetah-V: mujoco task, observation 9, action 6, 1000 steps
name: HalfCheetah-V
options: {}
