# Root config of recipes/train.py. Groups mirror the builders:
#   env      -> torchrl_gruode.envs.make_env(name, **options)
#   algo     -> the algorithm arguments of torchrl_gruode.agents.make_agent (+ policy_delay)
#   encoder  -> the encoder arguments of make_agent (+ env modifiers: frame_stack, full_observation)
#   logger   -> torchrl_gruode.training.make_logger
#   task_family (selected by each env file) -> the per-task settings of the code the paper
#              runs: gamma, sizes, batch, rollouts and updates, budget (REFERENCE.md section 5)
#   experiment -> presets on top: evaluation cadence, the CPU reproductions (cpu_classic)
# Order: values below < the env's task family < experiment < the command line.
defaults:
  - algo: sac
  - encoder: gruode
  - logger: csv
  - _self_
  - env: Pendulum-V    # after _self_ and encoder: its task family overrides their values
  - experiment: null   # last: a preset overrides the task family

seed: 0
device: cpu
resume: false          # true: continue from <run dir>/checkpoints (error if none); auto: if there is one
compile: false         # torch.compile the loss computation
init: torch            # network initialisation: torch | pomdp_baselines (small last layers, orthogonal cells)
precision: fp32        # fp32, or bf16: the update's matrix products in bf16 (fp32 masters, state, losses)
progress: true         # progress bar

frames:
  total: 50000         # environment frames
  init_random: 5000    # uniformly random actions first
  per_batch: 200       # frames collected between two update phases
updates_per_frame: 1.0 # gradient updates per collected frame (after init_random)

buffer:
  size: 1000000        # transitions
  num_slices: 64       # slices per batch
  slice_len: 64        # training steps per slice (the sampler draws one more for the targets)

optim:
  lr: 3.0e-4
  encoder_lr: null     # null: same as lr
  alpha_lr: 3.0e-4
  tau: 0.005
  gamma: 0.99
  grad_clip: null      # max gradient norm per parameter group; null: no clipping (norms still logged)
  num_cells: [256, 256]

eval:
  every_frames: 5000
  episodes: 5

checkpoint:
  every_frames: 10000  # also at the end; a multiple of the episode length cuts no episode
  keep: 1

log_every_updates: 100

guard:
  skip_nonfinite: 0    # updates in a row with a non-finite loss/gradient dropped before stopping

hydra:
  run:
    dir: outputs/${env.name}/${encoder.name}-${algo.name}/seed${seed}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: multirun/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}_${env.name}_${encoder.name}-${algo.name}_seed${seed}
