# Ant-F: mujoco task, observation 27, action 8, 1000 steps
name: Ant-F
options: {}
