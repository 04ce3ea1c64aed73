"""Training glue for the recipes: factories, the update step, checkpoints, evaluation, logging.

Importing it stores the config schema (:mod:`torchrl_gruode.training.schema`) in Hydra's
ConfigStore, which ``conf/train.yaml`` composes on.
"""

from torchrl_gruode.training import schema  # noqa: F401 (stores base_train & co. in the ConfigStore)
from torchrl_gruode.training.builders import (
    Updater,
    make_optimizer,
    make_replay_buffer,
    make_task_env,
    stored_keys,
    task_name,
)
from torchrl_gruode.training.checkpoint import (
    CheckpointError,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from torchrl_gruode.training.evaluation import evaluate
from torchrl_gruode.training.guard import NonFiniteError, NonFiniteGuard
from torchrl_gruode.training.logger import make_logger
from torchrl_gruode.training.resume import resume_checkpoint, truncate_logs
from torchrl_gruode.training.signals import Interrupted, StopOnSignal
from torchrl_gruode.training.validate import validate_config

__all__ = [
    "CheckpointError",
    "Interrupted",
    "NonFiniteError",
    "NonFiniteGuard",
    "StopOnSignal",
    "Updater",
    "evaluate",
    "latest_checkpoint",
    "load_checkpoint",
    "make_logger",
    "make_optimizer",
    "make_replay_buffer",
    "make_task_env",
    "resume_checkpoint",
    "save_checkpoint",
    "stored_keys",
    "task_name",
    "truncate_logs",
    "validate_config",
]
