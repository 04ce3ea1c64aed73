# SemiCircle-F: meta task, observation 4, action 2, 120 steps
name: SemiCircle-F
options: {}
