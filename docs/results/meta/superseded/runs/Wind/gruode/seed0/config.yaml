seed: 0
device: cpu
resume: auto
compile: false
init: pomdp_baselines
precision: fp32
allocator: retain
progress: true
updates_per_frame: 0.6666666666666666
log_every_updates: 100
frames:
  total: 22500
  init_random: 7500
  per_batch: 750
  init_updates: false
  random_actions: native
buffer:
  size: 1000000
  num_slices: 64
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
  every_frames: 1500
  episodes: 20
checkpoint:
  every_frames: 1500
  keep: 1
guard:
  skip_nonfinite: 0
env:
  name: Wind
  options: {}
  frame_stack: 1
  full_observation: false
algo:
  name: sac
  policy_delay: 1
  alpha_init: 0.2
encoder:
  name: gruode
  core: gruode
  inputs: oar
  hidden_size: 64
  context_size: 64
  features: params
  method: euler
  steps: 3
  dt: 0.1
  use_env_dt: false
  shared: false
  initial_state: zero
  burn_in: 0
  observation_embedding: 32
  action_embedding: 8
  reward_embedding: 0
loss:
  kl_weight: ${algo_kl_weight:${algo.name}}
  kl_prior: previous
  kl_reduction: sum
  target_encoders: true
logger:
  backend: csv
