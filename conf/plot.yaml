# recipes/plot.py: learning curves / final-return bars and the final-return table of runs.
#   python recipes/plot.py runs=multirun/20260101-120000 out_dir=docs/results/classic
#   python recipes/plot.py runs=[multirun/a,multirun/b] mode=bars out_dir=docs/results/irregular
# A path holding = or , (a multirun subfolder) is quoted: 'runs="multirun/x/encoder=gru,seed=1"'
defaults:
  - override hydra/job_logging: stdout   # log to the console only, no file
  - _self_

runs: ???              # a folder or a list: run folders, multirun folders, anything above them
out_dir: plots         # figure (PNG + PDF), results.md and results.csv go here
mode: curves           # curves: eval return vs frames | bars: final returns per variant (Figure 6)
name: null             # the figure's file stem; null: the mode (curves.png, bars.png)
tasks: null            # rows / panels to show, in this order; null: all, sorted
labels: null           # variants to show, in this order; null: all (gruode, gru, lstm, mlp, ... first)
label_keys: []         # dotted config keys added to the variant label, e.g. [algo.name]
precision: 1           # decimals in results.md
bold_best: true        # bold the best mean of each row

hydra:
  run:
    dir: .             # write nothing but the outputs above
  output_subdir: null
