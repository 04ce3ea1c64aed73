# SemiCircle-F: meta task, observation 5, action 2, 120 steps
defaults:
  - /task_family: semicircle   # gamma, sizes, batch, budget of this family
  - _self_
name: SemiCircle-F
options: {}
