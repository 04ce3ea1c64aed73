# recipes/plot.py config of the bf16 issue's learning check (issue 14; run from the repository
# root once `reproduce.sh precision` has committed runs):
#   python recipes/plot.py --config-dir docs/results/plots --config-name precision
# GRU-ODE SAC with bf16 matrix products (docs/results/precision/runs) against the fp32 GRU-ODE
# runs of the comparisons (docs/results/comparison/runs/<task>/gruode: the same commit,
# settings, budget and seeds). bf16 becomes the default only if the CIs of bf16 - fp32 on the
# area under the curve and the last 5 evaluations include 0 or favour bf16 on both tasks.
defaults:
  - plot
  - _self_
runs:
  - docs/results/comparison/runs/Pendulum-V/gruode
  - docs/results/comparison/runs/CartPole-V/gruode
  - docs/results/precision/runs
out_dir: docs/results/precision
tasks: [Pendulum-V, CartPole-V]
label_keys: [precision]
labels: ["gruode precision=fp32", "gruode precision=bf16"]
names:
  "gruode precision=fp32": "GRU-ODE, fp32"
  "gruode precision=bf16": "GRU-ODE, bf16"
compare:
  - ["gruode precision=bf16", "gruode precision=fp32"]
