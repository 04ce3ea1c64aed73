# SLAC (Lee et al. 2020) on vector observations: a two-level latent model (z1 32, z2 256,
# MLPs [256, 256], learning rate 1e-4) trained by its ELBO; SAC's critic on the detached
# latent samples, the actor on the history through the encoder (encoder=...). The model's
# transitions read dt when the encoder does (experiment=irregular). SLAC has no context KL on its
# actor's encoder: loss.kl_weight defaults to 0 here. model_kl_weight null: Han et al.'s balance,
# (observation size + 1) / z1_size.
# The keys and defaults: SLACConfig in torchrl_gruode/algorithms/slac.py.
defaults:
  - base_slac
  - _self_
