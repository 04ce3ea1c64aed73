# recipes/plot.py config of this folder's tables and figure (issue 11 item 8; run from the
# repository root):
#   python recipes/plot.py --config-dir docs/results/peer/arms --config-name plot_arms
# The four arms at the notebook protocol (reproduce.sh peer_arms) on Pendulum-V (gymnasium's
# v1), with pomdp-baselines' own code on v1 (HEAD 28cb5dd, 5 seeds run here) and the published
# pomdp-baselines LSTM-TD3 points as markers.
defaults:
  - plot
  - _self_
runs:
  - docs/results/peer/diagnostic/runs/Pendulum-V/lstm-td3-notebook
  - docs/results/peer/runs/Pendulum-V/gru-td3
  - docs/results/peer/runs/Pendulum-V/gruode-td3
  - docs/results/peer/runs/Pendulum-V/gruode-sac
  - docs/results/peer/pomdp-baselines-code/runs
out_dir: docs/results/peer/arms
reference: pomdp-baselines-lstm-td3
at_frames: [2000, 9000, 10000, 12000, 15000]
at_window: [12000, 15000]
names:
  "lstm-td3": "LSTM-TD3 (ours, notebook protocol)"
  "gru-td3": "GRU-TD3"
  "gruode-td3": "GRU-ODE TD3 (KL 0.5, 3 Euler sub-steps)"
  "gruode": "GRU-ODE SAC (KL 0.5, 3 Euler sub-steps)"
  "peer_lstm-td3": "LSTM-TD3, pomdp-baselines' code (HEAD, v1)"
compare:
  - ["gru-td3", "peer_lstm-td3"]
  - ["gruode-td3", "peer_lstm-td3"]
  - ["lstm-td3", "peer_lstm-td3"]
  - ["gruode-td3", "lstm-td3"]
  - ["gru-td3", "lstm-td3"]
  - ["gruode-td3", "gru-td3"]
  - ["gruode", "gruode-td3"]
  - ["gruode", "gru-td3"]
  - ["gruode", "peer_lstm-td3"]
