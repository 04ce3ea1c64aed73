# VRM (Han, Doya & Tani 2019): two variational recurrent models of (o, r, a) (LSTM 256, z 64,
# layers [128], decoder [128, 128], learning rate 8e-4), each trained by its ELBO only: the
# first-impression model for the first pretrain_updates (5000) updates, all in the first
# update phase (one block after frames.init_random, as VRM's code), then frozen; the
# keep-learning model from then on, with SAC on the observation and both models' detached
# states. The models read dt when the encoder would (experiment=irregular). model_kl_weight
# null: VRM's code's balance, (observation size + 1) / latent_size; on slice tasks VRM's code
# warms each window on up to 64 steps before it: encoder.burn_in=64, and reads the true
# previous action and reward at a window's start (buffer.zero_first_inputs has no effect
# here). separate_scale_nets=true: VRM's code's separate mean and scale MLPs.
# heads_read_reward=true (default, VRM's code's include_obs): the actor and critic read
# (o_t, r_t) beside both states, r_t the reward received on arriving at o_t (prev_reward;
# the target's: that of step t + 1); false: o_t and the states only.
# The keys and defaults: VRMConfig in torchrl_gruode/algorithms/vrm.py.
defaults:
  - base_vrm
  - _self_
