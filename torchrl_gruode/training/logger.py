"""Loggers for the recipes: TorchRL's CSV (default), TensorBoard and (offline) Weights & Biases."""

from __future__ import annotations

from pathlib import Path

from torchrl.record.loggers import Logger, get_logger

__all__ = ["LOGGERS", "make_logger"]

LOGGERS = ("csv", "tensorboard", "wandb", "none")


def make_logger(
    backend: str, log_dir: str | Path, exp_name: str, *, project: str = "torchrl_gruode", offline: bool = True
) -> Logger | None:
    """A TorchRL logger writing under ``log_dir/exp_name``.

    Args:
        backend: ``"csv"``, ``"tensorboard"``, ``"wandb"`` (offline by default,
            so no network is needed) or ``"none"``.
        log_dir: the run folder.
        exp_name: the experiment's name inside it.

    Examples:
        >>> import tempfile
        >>> logger = make_logger("csv", tempfile.mkdtemp(), "demo")
        >>> logger.log_scalar("eval/return", -150.0, step=1000)
        >>> make_logger("mlflow", ".", "x")
        Traceback (most recent call last):
        ...
        ValueError: unknown logger backend='mlflow'; choose one of ('csv', 'tensorboard', 'wandb', 'none')
    """
    if backend not in LOGGERS:
        raise ValueError(f"unknown logger backend={backend!r}; choose one of {LOGGERS}")
    if backend == "none":
        return None
    log_dir = str(log_dir)
    kwargs = dict(offline=offline, project=project) if backend == "wandb" else {}
    try:
        return get_logger(backend, logger_name=log_dir, experiment_name=exp_name, **kwargs)
    except ImportError as err:  # tensorboard / wandb are the optional [log] extra
        raise ImportError(
            f"logger={backend!r} needs {err.name or backend}, which is not installed: "
            f'pip install -e ".[log]" (or pick logger=csv)'
        ) from err
