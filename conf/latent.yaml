# recipes/latent.py: UMAP of the actor's contexts z_t coloured by the hidden state + a linear probe
# with controls (o_t, o_t - o_(t-1), [o_t, o_(t-1)], [o_t, a_(t-1), r_t]).
#   python recipes/latent.py ckpt_path=outputs/Pendulum-P/gruode-sac/seed0_20260101-120000
# A path holding = or , (a multirun subfolder) is quoted: 'ckpt_path="multirun/x/encoder=gru,seed=1"'
defaults:
  - override hydra/job_logging: stdout   # log to the console only, no file
  - _self_

ckpt_path: ???         # a run folder (its checkpoints/latest), a checkpoints folder, a checkpoint folder or state.pt
episodes: 70           # deterministic episodes of the run's eval env (70 x 0.3: 21 held out)
max_steps: null        # steps per episode at most; null: the task's episode length
hidden: null           # quantities to probe: names (theta_dot, theta, x, ...) or state indices;
                       # on a pendulum also theta_from_start (the angle unwrapped along the
                       # episode minus its first value, the paper's Fig. 3b);
                       # null: the task's first unobserved entry (Pendulum-V: the angle theta)
context_key: actor_context_loc   # z_t: the actor context's Gaussian mean
train_fraction: 0.7    # share of episodes the probe is fit on; the others score it
ridge_alpha: 1.0       # ridge penalty (features standardised on the training episodes)
controls: true         # probe the controls too (same split and penalty)
projection: umap       # umap | pca
color_scale: linear    # linear | symlog (the paper colours by the logarithm of the quantity)
umap:                  # umap.UMAP options (null values: the library's default)
  n_neighbors: 15
  min_dist: 0.1
  metric: euclidean
  n_epochs: null
  init: spectral
  compatibility_layout: true   # umap-learn >= 0.6: keep the 0.5 layout (dropped on older versions)
max_points: 4000       # points projected at most (a seeded subsample)
seed: 0                # torch, env, split, subsample and UMAP
out_dir: null          # null: <run folder>/latent/<checkpoint name>
name: latent           # file stem: <name>.png/.pdf/.json/.npz

hydra:
  run:
    dir: .             # write nothing but the outputs above
  output_subdir: null
