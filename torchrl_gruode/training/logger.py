"""Loggers for the recipes: TorchRL's CSV (default), TensorBoard and (offline) Weights & Biases."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from torchrl.record.loggers import Logger, get_logger

__all__ = ["LOGGERS", "make_logger", "missing_logger_package", "not_installed_message"]

LOGGERS = ("csv", "tensorboard", "wandb", "none")
#: The package each optional backend needs (the ``[log]`` extra).
_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}


def missing_logger_package(backend: str) -> str | None:
    """The package ``backend`` needs and this environment lacks, or None.

    Examples:
        >>> missing_logger_package("csv") is None
        True
    """
    package = _PACKAGES.get(backend)
    return package if package is not None and importlib.util.find_spec(package) is None else None


def not_installed_message(backend: str, package: str) -> str:
    """The error that names the missing package of ``backend`` and how to install it.

    Examples:
        >>> print(not_installed_message("wandb", "wandb"))
        logger='wandb' needs wandb, which is not installed: pip install -e ".[log]" (or pick logger=csv)
    """
    return f'logger={backend!r} needs {package}, which is not installed: pip install -e ".[log]" (or pick logger=csv)'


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
        raise ImportError(not_installed_message(backend, err.name or backend)) from err
