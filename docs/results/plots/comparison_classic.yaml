# recipes/plot.py config of the comparisons issue's classic tables and figure (issue 15; run
# from the repository root once `reproduce.sh comparison_classic` (and
# comparison_model_based) have committed runs to docs/results/comparison/runs):
#   python recipes/plot.py --config-dir docs/results/plots --config-name comparison_classic
# Variants: gruode, gru, lstm, mlp (SAC), vrm, gru-slac. Pairs: the defaults (gruode - gru,
# gruode - lstm, gru - lstm, gruode - vrm, gruode - gru-slac) and gruode - mlp.
defaults:
  - plot
  - _self_
runs: docs/results/comparison/runs
out_dir: docs/results/comparison/classic
tasks: [Pendulum-P, Pendulum-V, CartPole-P, CartPole-V]  # the paper's Table 1 order
labels: [gruode, gru, lstm, mlp, vrm, gru-slac]
compare:
  - ["gruode", "gru"]
  - ["gruode", "lstm"]
  - ["gru", "lstm"]
  - ["gruode", "mlp"]
  - ["gruode", "vrm"]
  - ["gruode", "gru-slac"]
