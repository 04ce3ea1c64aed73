backend: wandb         # offline by default (no network needed); needs the `log` extra
offline: true
project: torchrl_gruode
