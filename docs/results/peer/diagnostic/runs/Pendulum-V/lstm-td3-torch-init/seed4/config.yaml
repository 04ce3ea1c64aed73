env:
  name: Pendulum-V
  options: {}
algo:
  name: td3
  exploration_noise: 0.1
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 1
encoder:
  name: lstm
  core: lstm
  inputs: oar
  hidden_size: 128
  context_size: 64
  features: params
  method: euler
  steps: 1
  dt: 0.1
  use_env_dt: false
  shared: false
  initial_state: zero
  burn_in: 0
  kl_weight: 0
  kl_prior: previous
  kl_reduction: sum
  target_encoders: true
  observation_embedding: 32
  action_embedding: 8
  reward_embedding: 8
  frame_stack: 1
  full_observation: false
logger:
  backend: csv
seed: 4
device: cpu
resume: true
compile: false
progress: false
frames:
  total: 15000
  init_random: 1000
  per_batch: 200
updates_per_frame: 1.0
buffer:
  size: 1000000
  num_slices: 32
  slice_len: 64
optim:
  lr: 0.0003
  encoder_lr: null
  alpha_lr: 0.0003
  tau: 0.005
  gamma: 0.9
  grad_clip: null
  num_cells:
  - 128
  - 128
eval:
  every_frames: 1000
  episodes: 10
checkpoint:
  every_frames: 5000
  keep: 1
log_every_updates: 200
