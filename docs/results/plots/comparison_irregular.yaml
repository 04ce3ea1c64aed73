# recipes/plot.py config of the comparisons issue's irregular-time tables and figures (issue
# 15; run from the repository root once `reproduce.sh comparison_irregular` (and
# comparison_model_based) have committed runs to docs/results/comparison/runs):
#   python recipes/plot.py --config-dir docs/results/plots --config-name comparison_irregular
# Curves and final-value bars. Variants: gruode+dt (the env's dt), gruode (a constant dt: the
# control), gru+dt (dt as an input), gru (no dt), vrm+dt, gru+dt-slac. Every arm's encoder
# reads the per-step reward before the surrogate scaling, so only the +dt arms see dt.
defaults:
  - plot
  - _self_
runs: docs/results/comparison/runs
out_dir: docs/results/comparison/irregular
mode: bars
tasks: [Pendulum-P-irregular, Pendulum-V-irregular, CartPole-P-irregular, CartPole-V-irregular]  # the paper's Table 1 order
labels: [gruode+dt, gruode, gru+dt, gru, vrm+dt, gru+dt-slac]
names:
  "gruode": "GRU-ODE, constant dt (control)"
compare:
  - ["gruode+dt", "gruode"]
  - ["gruode+dt", "gru+dt"]
  - ["gruode+dt", "gru"]
  - ["gru+dt", "gru"]
  - ["gruode+dt", "vrm+dt"]
  - ["gruode+dt", "gru+dt-slac"]
