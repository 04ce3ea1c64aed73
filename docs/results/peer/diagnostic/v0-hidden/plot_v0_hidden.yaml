# recipes/plot.py config of this folder's tables and figure (run from the repository root):
#   python recipes/plot.py --config-dir docs/results/peer/diagnostic/v0-hidden --config-name plot_v0_hidden
defaults:
  - plot
  - _self_
runs:
  - docs/results/peer/diagnostic/runs/Pendulum-V/lstm-td3-notebook-v0-hidden
  - docs/results/peer/diagnostic/runs/Pendulum-V/lstm-td3-notebook-v0
  - docs/results/peer/pomdp-baselines-code/runs-265c7bb
out_dir: docs/results/peer/diagnostic/v0-hidden
reference: pomdp-baselines-lstm-td3
at_frames: [2000, 9000, 10000, 12000, 15000]
at_window: [12000, 15000]
label_keys: [encoder.features]   # heads on h_t (hidden) or on the context head's (mean, log-variance)
names:
  "lstm encoder.features=hidden-td3": "ours, notebook protocol, v0, heads on h_t"
  "lstm encoder.features=params-td3": "ours, notebook protocol, v0, heads on (mean, log-var)"
  "peer_lstm_265c7bb encoder.features=params-td3": "pomdp-baselines 265c7bb, Pendulum-v0"
compare:
  - ["lstm encoder.features=hidden-td3", "peer_lstm_265c7bb encoder.features=params-td3"]
  - ["lstm encoder.features=hidden-td3", "lstm encoder.features=params-td3"]
