seed: 3
device: cpu
resume: auto
compile: false
init: pomdp_baselines
precision: fp32
allocator: retain
progress: true
updates_per_frame: 1.0
log_every_updates: 100
frames:
  total: 15000
  init_random: 1000
  per_batch: 200
  init_updates: true
  random_actions: native
buffer:
  size: 1000000
  num_slices: 32
  slice_len: -1
  inside_episodes: true
  zero_first_inputs: true
optim:
  lr: 0.0003
  encoder_lr: null
  alpha_lr: 0.0003
  decoder_lr: null
  tau: 0.005
  gamma: 0.9
  grad_clip: null
  sequential: true
  num_cells:
  - 128
  - 128
  head_shortcut: true
eval:
  every_frames: 1000
  episodes: 10
checkpoint:
  every_frames: 1000
  keep: 1
guard:
  skip_nonfinite: 0
env:
  name: Pendulum-P
  options: {}
  frame_stack: 1
  full_observation: false
algo:
  name: sac
  policy_delay: 1
  alpha_init: 0.2
encoder:
  name: gru
  core: gru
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
  observation_embedding: 32
  action_embedding: 8
  reward_embedding: 8
loss:
  kl_weight: ${algo_kl_weight:${algo.name}}
  kl_prior: previous
  kl_reduction: sum
  target_encoders: true
logger:
  backend: csv
