# CSV files under <run dir>/logs (the default; read by recipes/plot.py).
defaults:
  - base_csv
  - _self_
