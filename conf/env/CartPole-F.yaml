# CartPole-F: classic task, observation 4, action 1, 1000 steps
name: CartPole-F
options: {}
