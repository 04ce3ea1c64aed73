# Off-policy VariBAD (Zintgraf et al. 2020; the SAC variant of Dorfman et al. 2021, BOReL):
# one belief encoder trained by the ELBO (reward decoder [64, 32], KL to the previous belief),
# SAC on the observation and the detached belief. VariBAD's KL weight is 1.0: loss.kl_weight=1.0.
# The keys and defaults: VariBADConfig in torchrl_gruode/training/schema.py.
defaults:
  - base_varibad
  - _self_
