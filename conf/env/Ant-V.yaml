# Ant-V: mujoco task, observation 14, action 8, 1000 steps
name: Ant-V
options: {}
