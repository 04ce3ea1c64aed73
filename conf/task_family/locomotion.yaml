# @package _global_
# Locomotion, PyBullet (AntBLT, HalfCheetahBLT, HopperBLT, WalkerBLT) and MuJoCo (Ant,
# HalfCheetah, Hopper, Walker), -P, -V, -F: the paper's settings (its Tables 2-3 and
# section 4.2; the same as the authors' configs/, ../shared/REFERENCE.md section 5).
# Episode length 1000.
defaults:
  - authors_update     # the authors' update (initialisation, order, heads, windows)
  - _self_
optim:
  gamma: 0.99
  num_cells: [256, 256]
buffer:
  num_slices: 64
  slice_len: 64
encoder:
  hidden_size: 128
  observation_embedding: 32
  action_embedding: 16
  reward_embedding: 16
frames:
  init_random: 10000     # 10 random rollouts x 1000 steps
  per_batch: 1000        # 1 rollout per iteration
  init_updates: true     # init_random x updates_per_frame updates in one block first (learner.py)
  total: 1510000         # (10 random + 1500 iterations x 1) rollouts x 1000 steps (learner.py's
                         # n_env_steps_total counts the random pool; the paper's 1.5M)
updates_per_frame: 1.0   # 1.0 update per collected frame
