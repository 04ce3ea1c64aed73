# recipes/plot.py config of the meta-RL tables and figure (issue 16; run from the repository
# root once `reproduce.sh meta` has committed runs to docs/results/meta/runs):
#   python recipes/plot.py --config-dir docs/results/meta --config-name plot_meta
# Variants: gruode-sac (GRU-ODE), gru-sac (GRU, no KL: RMF), pearl, gru-varibad (off-policy
# VariBAD), oracle-sac (the -F task), gru-rl2, gru-varibad_ppo (on-policy VariBAD).
defaults:
  - plot
  - _self_
runs: docs/results/meta/runs
out_dir: docs/results/meta
tasks: [SemiCircle, Wind, HalfCheetahDir]
compare:
  - ["gruode-sac", "gru-sac"]
  - ["gruode-sac", "pearl"]
  - ["gruode-sac", "gru-varibad"]
  - ["gruode-sac", "gru-rl2"]
  - ["gruode-sac", "gru-varibad_ppo"]
  - ["oracle-sac", "gruode-sac"]
