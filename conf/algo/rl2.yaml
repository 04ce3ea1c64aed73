# RL2 (Duan et al. 2016): on-policy PPO (TorchRL's ClipPPOLoss and GAE) whose recurrent core keeps
# its state across the episodes of one task (a trial) and resets between trials. Trained by
# torchrl_gruode/training/on_policy.py: frames.per_batch fresh frames per iteration, then
# ppo_epochs x num_minibatches updates on whole trials (frames.init_random, updates_per_frame
# and buffer.* are not used). On the meta tasks one episode already is the task's rollouts
# (episodes_per_trial=1). Duan et al. have no context KL: loss.kl_weight defaults to 0 here (RL2.default_kl_weight).
# The keys and defaults: RL2Config in torchrl_gruode/algorithms/rl2.py (defaults: the RL2 class).
defaults:
  - base_rl2
  - _self_
