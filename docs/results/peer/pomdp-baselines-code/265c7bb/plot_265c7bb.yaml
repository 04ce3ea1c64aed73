# recipes/plot.py config of this folder's tables and figure (run from the repository root):
#   python recipes/plot.py --config-dir docs/results/peer/pomdp-baselines-code/265c7bb --config-name plot_265c7bb
# pomdp-baselines' own code, 5 seeds to 15k: its first commit 265c7bb on gym 0.18's
# Pendulum-v0 (the published run's code and env) against its HEAD 28cb5dd on gym 0.21's
# Pendulum-v1, and against ours with every known difference removed (notebook protocol,
# v0 dynamics, heads on h_t).
defaults:
  - plot
  - _self_
runs:
  - docs/results/peer/pomdp-baselines-code/runs-265c7bb
  - docs/results/peer/pomdp-baselines-code/runs
  - docs/results/peer/diagnostic/runs/Pendulum-V/lstm-td3-notebook-v0-hidden
out_dir: docs/results/peer/pomdp-baselines-code/265c7bb
reference: pomdp-baselines-lstm-td3
at_frames: [2000, 9000, 10000, 12000, 15000]
at_window: [12000, 15000]
names:
  "peer_lstm_265c7bb-td3": "pomdp-baselines 265c7bb, Pendulum-v0"
  "peer_lstm-td3": "pomdp-baselines HEAD 28cb5dd, Pendulum-v1"
  "lstm-td3": "ours, notebook protocol, v0, heads on h_t"
compare:
  - ["peer_lstm_265c7bb-td3", "peer_lstm-td3"]
  - ["lstm-td3", "peer_lstm_265c7bb-td3"]
