# Wind-F: meta task, observation 4, action 2, 75 steps
defaults:
  - /task_family: wind   # gamma, sizes, batch, budget of this family
  - _self_
name: Wind-F
options: {}
