# Hopper-V: mujoco task, observation 6, action 3, 1000 steps
name: Hopper-V
options: {}
