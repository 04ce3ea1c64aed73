# HalfCheetahDir-F: meta task, observation 18, action 6, 400 steps
name: HalfCheetahDir-F
options: {}
