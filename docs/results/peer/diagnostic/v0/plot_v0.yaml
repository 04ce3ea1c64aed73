# recipes/plot.py config of this folder's tables and figure (run from the repository root):
#   python recipes/plot.py --config-dir docs/results/peer/diagnostic/v0 --config-name plot_v0
defaults:
  - plot
  - _self_
runs:
  - docs/results/peer/runs/Pendulum-V/lstm-td3
  - docs/results/peer/diagnostic/runs/Pendulum-V/lstm-td3-notebook-v0
  - docs/results/peer/pomdp-baselines-code/runs
  - docs/results/peer/pomdp-baselines-code/runs-265c7bb
out_dir: docs/results/peer/diagnostic/v0
reference: pomdp-baselines-lstm-td3
at_frames: [2000, 9000, 10000, 12000, 15000]
at_window: [12000, 15000]
label_keys: [frames.random_actions]   # tells our two arms apart (spec: the learner.py block runs)
names:
  "lstm frames.random_actions=native-td3": "ours, notebook protocol, Pendulum-v0"
  "lstm frames.random_actions=spec-td3": "ours, learner.py block, Pendulum-v1"
  "peer_lstm frames.random_actions=spec-td3": "pomdp-baselines HEAD, Pendulum-v1"
  "peer_lstm_265c7bb frames.random_actions=spec-td3": "pomdp-baselines 265c7bb, Pendulum-v0"
compare:
  - ["lstm frames.random_actions=native-td3", "peer_lstm_265c7bb frames.random_actions=spec-td3"]
  - ["lstm frames.random_actions=native-td3", "lstm frames.random_actions=spec-td3"]
  - ["lstm frames.random_actions=spec-td3", "peer_lstm frames.random_actions=spec-td3"]
