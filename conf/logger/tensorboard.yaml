backend: tensorboard   # needs the `log` extra: pip install -e ".[log]"
