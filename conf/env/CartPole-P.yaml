# CartPole-P: classic task, observation 2, action 1, 1000 steps
defaults:
  - /task_family: cartpole   # gamma, sizes, batch, budget of this family
  - _self_
name: CartPole-P
options: {}
