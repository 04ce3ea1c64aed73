# @package _global_
# The reproductions of docs/results on a 2-core CPU (about 13 minutes per run, one
# torch thread): the paper's method and settings, scaled down where a CPU needs it.
# Differences from the paper's settings (REFERENCE.md section 1): 16 slices of 32
# steps (not 64 x 64), GRU hidden 64 and context 32 (not 128), MLPs [128, 128]
# (not [256, 256]), 20k frames with one update per frame.
frames:
  total: 20000
  init_random: 1000
  per_batch: 200
updates_per_frame: 1.0
buffer:
  num_slices: 16
  slice_len: 32
encoder:
  hidden_size: 64
  context_size: 32
optim:
  num_cells: [128, 128]
eval:
  every_frames: 1000
  episodes: 5
checkpoint:
  every_frames: 5000
log_every_updates: 200
progress: false
