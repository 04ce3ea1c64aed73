# Root config of recipes/train.py. Every default (and its type) is stated once, in the
# structured config torchrl_gruode/training/schema.py (TrainConfig, stored as base_train):
# a misspelt key or a value of the wrong type is an error naming the key at composition.
# Groups mirror the builders:
#   env      -> torchrl_gruode.envs.make_env(name, **options) (+ frame_stack, full_observation)
#   algo     -> the algorithm arguments of torchrl_gruode.agents.make_agent (+ policy_delay)
#   encoder  -> the encoder arguments of make_agent; every file inherits base_encoder
#   logger   -> torchrl_gruode.training.make_logger
#   task_family (selected by each env file) -> the per-task settings of the code the paper
#              runs: gamma, sizes, batch, rollouts and updates, budget (REFERENCE.md section 5)
#   experiment -> presets on top: evaluation cadence, the CPU reproductions (cpu_classic)
# Order: the schema < algo, encoder, logger < the env's task family < experiment < the command line.
defaults:
  - base_train         # the schema: every key, its type and its default
  - algo: sac
  - encoder: gruode
  - logger: csv
  - _self_
  - env: Pendulum-V    # after the encoder: its task family overrides the encoder's sizes
  - experiment: null   # last: a preset overrides the task family

hydra:
  run:
    dir: outputs/${env.name}/${encoder.name}-${algo.name}/seed${seed}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: multirun/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}_${env.name}_${encoder.name}-${algo.name}_seed${seed}
