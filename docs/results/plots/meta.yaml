# recipes/plot.py config of the meta-RL tables and figure (issue 16; run from the repository
# root once `reproduce.sh meta` has committed runs to docs/results/meta/runs):
#   python recipes/plot.py --config-dir docs/results/plots --config-name meta
# Variants: gruode (GRU-ODE SAC), gru (GRU SAC, no KL: RMF), pearl, gru-varibad (off-policy
# VariBAD), oracle (SAC on the -F task), gru-rl2, gru-varibad_ppo (on-policy VariBAD).
defaults:
  - plot
  - _self_
runs: docs/results/meta/runs
out_dir: docs/results/meta
tasks: [SemiCircle, Wind, HalfCheetahDir]
labels: [gruode, gru, pearl, gru-varibad, gru-rl2, gru-varibad_ppo, oracle]
# the paper's reference returns (its Oracle and Markovian agents): lines in the panels, a table in results.md
reference: [paper-semicircle-oracle, paper-semicircle-markovian, paper-wind-oracle, paper-wind-markovian]
compare:
  - ["gruode", "gru"]
  - ["gruode", "pearl"]
  - ["gruode", "gru-varibad"]
  - ["gruode", "gru-rl2"]
  - ["gruode", "gru-varibad_ppo"]
  - ["oracle", "gruode"]
