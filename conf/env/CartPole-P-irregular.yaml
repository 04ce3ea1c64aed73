# CartPole-P with irregular observation times: dt ~ U(0, 2 * 0.05] per step,
# physics over exactly that interval, surrogate reward r * dt / delta.
defaults:
  - /task_family: cartpole   # gamma, sizes, batch, budget of this family
  - _self_
name: CartPole-P
options:
  dt_sampling: uniform
  delta: 0.05
