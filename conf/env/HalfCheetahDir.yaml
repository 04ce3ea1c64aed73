# HalfCheetahDir: meta task, observation 17, action 6, 400 steps
name: HalfCheetahDir
options: {}
