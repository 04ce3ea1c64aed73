# recipes/plot.py: learning curves (+ final-return bars), statistics and results tables of runs.
#   python recipes/plot.py runs=multirun/20260101-120000 out_dir=docs/results/classic
#   python recipes/plot.py runs=[multirun/a,multirun/b] mode=bars out_dir=docs/results/irregular
# A path holding = or , (a multirun subfolder) is quoted: 'runs="multirun/x/encoder=gru,seed=1"'
defaults:
  - override hydra/job_logging: stdout   # log to the console only, no file
  - _self_

runs: ???              # a folder or a list: run folders, multirun folders, anything above them
out_dir: plots         # figures (PNG + PDF), results.md, results.csv, comparisons.csv go here
mode: curves           # curves: curves.png | bars: curves.png and bars.png (final returns, Figure 6)
name: null             # the mode's figure's file stem; null: the mode (curves.png, bars.png)
formats: [png, pdf]    # the figures' files: any of png, pdf, svg
tasks: null            # panels / rows to show, in this order; null: all, in the paper's order
labels: null           # variants to show, in this order; null: all (gruode, gru, lstm, mlp, ... first)
label_keys: []         # dotted config keys added to the variant, e.g. [loss.target_encoders]
names: {}              # raw variant -> its label in words, over the built-in rule (gruode: GRU-ODE)
                       # (entries need a +: '+names.gru=Plain GRU', '+names={gru+dt: GRU with dt}'; clip likewise)
k: 5                   # last_k: the mean of each seed's last k evaluations
compare: null          # pairs [a, b] compared (a - b) where a task has both; null: the defaults
                       # (torchrl_gruode.analysis.tables.DEFAULT_PAIRS: gruode - gru, gruode+dt - gruode, ...;
                       # a task with two variants and no default pair: those two)
level: 0.95            # confidence level of the bootstrap CIs (the curves' band and the differences)
n_boot: 10000          # bootstrap resamples of the differences
seed: 0                # the bootstrap's seed
clip: {}               # task -> [lo, hi]: the band's clip range, over the built-in return ranges
precision: 1           # decimals in results.md
bold_best: false       # bold each task's best mean per metric
at_frames: null        # e.g. [2000,9000,12000,15000]: also at_frames.md/.csv, each seed's eval there
at_window: null        # e.g. [12000,15000]: and the mean of each seed's evaluations in that range
reference: null        # name(s) of entries of `references` to draw and list in results.md, e.g. pomdp-baselines-lstm-td3
references:            # published results: task, a legend label, and frames + returns (points) or level
                       # (a return at an unstated budget: a dashed line); marker, color optional
  pomdp-baselines-lstm-td3:   # pomdp-baselines example.ipynb, one run (REFERENCE.md section 3)
    task: Pendulum-V
    frames: [2000, 9000, 12000, 31000]
    returns: [-1689.0, -172.0, -139.0, -183.5]
    label: LSTM-TD3, pomdp-baselines (published, 1 run)
    marker: D
    color: black
  # the reference returns of the paper's meta-RL tasks (REFERENCE.md section 3: Oracle / Markovian)
  paper-semicircle-oracle:
    task: SemiCircle
    level: 103.3
    label: Oracle, paper
    color: black
  paper-semicircle-markovian:
    task: SemiCircle
    level: 12.4
    label: Markovian, paper
    color: gray
  paper-wind-oracle:
    task: Wind
    level: 63.7
    label: Oracle, paper
    color: black
  paper-wind-markovian:
    task: Wind
    level: 18.4
    label: Markovian, paper
    color: gray

hydra:
  run:
    dir: .             # write nothing but the outputs above
  output_subdir: null
