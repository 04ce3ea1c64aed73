# Hopper-P: mujoco task, observation 5, action 3, 1000 steps
name: Hopper-P
options: {}
