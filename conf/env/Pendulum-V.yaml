# Pendulum-V: classic task, observation 1, action 1, 200 steps
name: Pendulum-V
options: {}
