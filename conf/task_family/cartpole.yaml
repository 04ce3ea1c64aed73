# @package _global_
# CartPole-P, -V, -F and their irregular versions: the settings of the code the paper runs
# (the authors' configs/, as pomdp-baselines'; ../shared/REFERENCE.md section 5; their
# cart-pole is discrete, with SAC-discrete; ours is the continuous one of the paper's Table 1).
# Episode length 1000. The authors count rollouts (episodes), we count frames: an episode
# that fails early is shorter than 1000 steps, so 5 random rollouts are far fewer frames than
# frames.init_random below, and an update phase comes every 1000 frames, not after each episode.
defaults:
  - authors_update     # the authors' update (initialisation, order, heads, windows)
  - _self_
optim:
  gamma: 0.9
  num_cells: [128, 128]
buffer:
  num_slices: 32
  # CPU deviation: the authors sample whole episodes (slice_len: -1), 32 of up to 1000
  # steps per update, which a 2-core CPU cannot run in reasonable time; 32 slices of 64
  # steps are the closest that fit. The authors' value: buffer.slice_len=-1.
  slice_len: 64
encoder:
  hidden_size: 128
  observation_embedding: 32
  action_embedding: 8
  reward_embedding: 8
frames:
  init_random: 5000      # 5 random rollouts x 1000 steps
  per_batch: 1000        # 1 rollout per iteration
  init_updates: true     # init_random x updates_per_frame updates in one block first (learner.py)
  total: 1005000         # (5 random + 1000 iterations x 1) rollouts x 1000 steps (learner.py's
                         # n_env_steps_total counts the random pool)
updates_per_frame: 1.0   # 1.0 update per collected frame
