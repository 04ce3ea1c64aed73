# CartPole-P: classic task, observation 2, action 1, 1000 steps
name: CartPole-P
options: {}
