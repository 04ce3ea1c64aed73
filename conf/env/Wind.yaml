# Wind: meta task, observation 2, action 2, 75 steps
name: Wind
options: {}
