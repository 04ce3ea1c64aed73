# Pendulum-V: classic task, observation 1, action 1, 200 steps
defaults:
  - /task_family: pendulum   # gamma, sizes, batch, budget of this family
  - _self_
name: Pendulum-V
options: {}
