# SemiCircle: meta task, observation 2, action 2, 120 steps
name: SemiCircle
options: {}
