# SemiCircle: meta task, observation 3 (x, y, rollout flag), action 2, 120 steps
defaults:
  - /task_family: semicircle   # gamma, sizes, batch, budget of this family
  - _self_
name: SemiCircle
options: {}
