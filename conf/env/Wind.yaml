# Wind: meta task, observation 2, action 2, 75 steps
defaults:
  - /task_family: wind   # gamma, sizes, batch, budget of this family
  - _self_
name: Wind
options: {}
