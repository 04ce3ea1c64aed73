# Ant-P: mujoco task, observation 13, action 8, 1000 steps
name: Ant-P
options: {}
