# Pendulum-F: classic task, observation 3, action 1, 200 steps
name: Pendulum-F
options: {}
