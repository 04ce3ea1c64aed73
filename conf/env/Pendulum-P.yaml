# Pendulum-P: classic task, observation 2, action 1, 200 steps
name: Pendulum-P
options: {}
