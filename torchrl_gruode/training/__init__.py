"""Training glue for the recipes: factories, the update step, checkpoints, evaluation, logging."""

from torchrl_gruode.training.builders import (
    Updater,
    make_optimizer,
    make_replay_buffer,
    make_task_env,
    stored_keys,
    task_name,
)
from torchrl_gruode.training.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from torchrl_gruode.training.evaluation import evaluate
from torchrl_gruode.training.logger import make_logger

__all__ = [
    "Updater",
    "evaluate",
    "latest_checkpoint",
    "load_checkpoint",
    "make_logger",
    "make_optimizer",
    "make_replay_buffer",
    "make_task_env",
    "save_checkpoint",
    "stored_keys",
    "task_name",
]
