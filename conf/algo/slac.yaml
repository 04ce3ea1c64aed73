# SLAC (Lee et al. 2020) on vector observations as Han et al. 2019 port it (VRM's repository,
# alternatives/slac.py): a two-level latent model (z1 32, z2 256, Tanh MLPs [256, 256], learning
# rate 1e-4; activation=relu for SLAC's) trained by its ELBO, the observation decoder's scale
# predicted (observation_std null; a number fixes it, SLAC's image decoder: 0.316) and both
# decoders reading the prior's z1 sample (decode_from=prior; posterior: SLAC's ELBO), pre-trained
# for 5000 updates (the port's); SAC's critic on the detached latent samples, the actor on the
# history through the encoder (encoder=...). The model's transitions read dt when the encoder does
# (experiment=irregular); encoder.burn_in warms the model's filter too (outside the ELBO). SLAC has
# no context KL on its actor's encoder: loss.kl_weight defaults to 0 here. model_kl_weight null:
# Han et al.'s balance, (observation size + 1) / z1_size.
# The keys and defaults: SLACConfig in torchrl_gruode/algorithms/slac.py.
defaults:
  - base_slac
  - _self_
