# @package _global_
# The reproductions of docs/results on a 2-core CPU (about 13 minutes per run, one
# torch thread): the paper's method, scaled down where a CPU needs it.
# Differences from the paper's settings (REFERENCE.md section 1): 16 slices of 32
# steps (not 64 x 64), GRU hidden 64 and context 32 (not 128), MLPs [128, 128]
# (not [256, 256]), 20k frames with one update per frame.
# Every value the task families (conf/task_family/) or the encoder files set differently
# is pinned here, so that these runs stay the ones committed under docs/results: gamma
# 0.99, embeddings 32/16/16 and one Euler step per interval (not the settings of the
# code the paper runs, REFERENCE.md section 5: gamma 0.9, 32 whole episodes, 32/8/8, 3
# sub-steps), and our own update (PyTorch's initialisation, one joint step, heads on the raw
# o and a, windows from any step; not the authors' update, conf/task_family/authors_update.yaml).
init: torch
frames:
  total: 20000
  init_random: 1000
  per_batch: 200
  init_updates: false
  random_actions: spec
updates_per_frame: 1.0
buffer:
  num_slices: 16
  slice_len: 32
  inside_episodes: false
  zero_first_inputs: false
encoder:
  hidden_size: 64
  context_size: 32
  observation_embedding: 32
  action_embedding: 16
  reward_embedding: 16
  steps: 1
optim:
  gamma: 0.99
  num_cells: [128, 128]
  sequential: false
  head_shortcut: false
eval:
  every_frames: 1000
  episodes: 5
checkpoint:
  every_frames: 5000
log_every_updates: 200
progress: false
