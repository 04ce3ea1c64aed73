# Wind-F: meta task, observation 4, action 2, 75 steps
name: Wind-F
options: {}
