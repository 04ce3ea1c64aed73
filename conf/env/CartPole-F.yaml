# CartPole-F: classic task, observation 4, action 1, 1000 steps
defaults:
  - /task_family: cartpole   # gamma, sizes, batch, budget of this family
  - _self_
name: CartPole-F
options: {}
