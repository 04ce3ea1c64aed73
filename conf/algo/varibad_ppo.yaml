# On-policy VariBAD (Zintgraf et al. 2020): PPO (RL2's: TorchRL's ClipPPOLoss and GAE over whole
# trials) on the observation and the detached belief of one recurrent encoder, which only the ELBO
# trains (reward decoder [64, 32], KL to the previous belief; decoders at optim.decoder_lr), as
# VariBAD's code: after each iteration's PPO epochs, num_vae_updates steps on vae_batch_num_trajs
# trials from a buffer of the last size_vae_buffer trials (0: the ELBO with each PPO minibatch).
# Trained by torchrl_gruode/training/on_policy.py like algo=rl2 (frames.init_random,
# updates_per_frame and buffer.* are not used). VariBAD's HalfCheetahDir settings (KL weight 0.1, belief 5,
# PPO clip 0.1, ...): VARIBAD_CHEETAH in docs/results/reproduce.sh.
# The keys and defaults: VariBADPPOConfig in torchrl_gruode/algorithms/varibad_ppo.py.
defaults:
  - base_varibad_ppo
  - _self_
