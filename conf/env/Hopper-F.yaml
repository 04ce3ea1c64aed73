# Hopper-F: mujoco task, observation 11, action 3, 1000 steps
name: Hopper-F
options: {}
