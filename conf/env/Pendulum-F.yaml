# Pendulum-F: classic task, observation 3, action 1, 200 steps
defaults:
  - /task_family: pendulum   # gamma, sizes, batch, budget of this family
  - _self_
name: Pendulum-F
options: {}
