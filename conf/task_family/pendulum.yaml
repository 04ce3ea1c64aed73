# @package _global_
# Pendulum-P, -V, -F and their irregular versions: the settings of the code the paper runs
# (the authors' configs/, as pomdp-baselines'; ../shared/REFERENCE.md section 5).
# Episode length 200; an iteration collects rollouts, then updates (see conf/train.yaml).
defaults:
  - authors_update     # the authors' update (initialisation, order, heads, windows)
  - _self_
optim:
  gamma: 0.9
  num_cells: [128, 128]
buffer:
  num_slices: 32
  slice_len: -1          # whole episodes (sampled_seq_len: -1)
encoder:
  hidden_size: 128
  observation_embedding: 32
  action_embedding: 8
  reward_embedding: 8
frames:
  init_random: 1000      # 5 random rollouts x 200 steps
  per_batch: 200         # 1 rollout per iteration
  init_updates: true     # init_random x updates_per_frame updates in one block first (learner.py)
  total: 51000           # (5 random + 250 iterations x 1) rollouts x 200 steps: learner.py's
                         # n_env_steps_total counts the random pool (the paper's plots end at 50k)
updates_per_frame: 1.0   # 1.0 update per collected frame
