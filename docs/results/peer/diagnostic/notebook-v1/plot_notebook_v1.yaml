# recipes/plot.py config of this folder's tables and figure (run from the repository root):
#   python recipes/plot.py --config-dir docs/results/peer/diagnostic/notebook-v1 --config-name plot_notebook_v1
# Ours with the notebook protocol on gymnasium's Pendulum-v1 (reproduce.sh peer_notebook,
# cbba019) against our learner.py-block runs (8ca3477) and pomdp-baselines HEAD, both on v1.
defaults:
  - plot
  - _self_
runs:
  - docs/results/peer/diagnostic/runs/Pendulum-V/lstm-td3-notebook
  - docs/results/peer/runs/Pendulum-V/lstm-td3
  - docs/results/peer/pomdp-baselines-code/runs
out_dir: docs/results/peer/diagnostic/notebook-v1
reference: pomdp-baselines-lstm-td3
at_frames: [2000, 9000, 10000, 12000, 15000]
at_window: [12000, 15000]
label_keys: [frames.random_actions]
names:
  "lstm frames.random_actions=native-td3": "ours, notebook protocol, Pendulum-v1"
  "lstm frames.random_actions=spec-td3": "ours, learner.py block, Pendulum-v1"
  "peer_lstm frames.random_actions=spec-td3": "pomdp-baselines HEAD, Pendulum-v1"
compare:
  - ["lstm frames.random_actions=native-td3", "peer_lstm frames.random_actions=spec-td3"]
  - ["lstm frames.random_actions=native-td3", "lstm frames.random_actions=spec-td3"]
