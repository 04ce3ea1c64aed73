"""Atomic checkpoints: a killed run never leaves a broken one.

Each checkpoint is a folder ``<root>/step_<frames>/`` holding ``state.pt``
(networks, optimizers, entropy coefficient, target networks, counters and
random states) and ``buffer/`` (the replay buffer, through TorchRL's
``ReplayBuffer.dumps``). It is written under a temporary name, flushed, then
renamed into place, and only then does ``<root>/latest`` (itself replaced with
``os.replace``) point at it. Older folders are removed after the pointer moved,
so at any instant the pointer names a complete checkpoint.
"""

from __future__ import annotations

import os
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["save_checkpoint", "load_checkpoint", "latest_checkpoint", "rng_state", "set_rng_state"]

LATEST = "latest"


def rng_state() -> dict[str, Any]:
    """The random states of torch, numpy and ``random``.

    Examples:
        >>> state = rng_state()
        >>> sorted(state)
        ['numpy', 'python', 'torch']
    """
    return {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned.

    Examples:
        >>> import torch
        >>> s = rng_state(); a = torch.rand(1); set_rng_state(s)
        >>> bool(torch.rand(1) == a)
        True
    """
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save_checkpoint(root: str | Path, name: str, state: dict[str, Any], buffer=None, *, keep: int = 1) -> Path:
    """Write ``state`` (and ``buffer``) as checkpoint ``name`` under ``root``, atomically.

    Args:
        root: the checkpoints folder.
        name: the checkpoint's folder name (e.g. ``"step_000010000"``).
        state: anything ``torch.save`` takes (state dicts, counters, rng states).
        buffer: a TorchRL replay buffer saved with ``buffer.dumps`` (optional).

    Keyword Args:
        keep: how many checkpoints to keep (the newest ones).

    Returns:
        The checkpoint's folder.

    Examples:
        >>> import tempfile
        >>> root = tempfile.mkdtemp()
        >>> path = save_checkpoint(root, "step_1", {"frames": 1})
        >>> load_checkpoint(root)[0]["frames"]
        1
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    final = root / name
    tmp = root / f".{name}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    with open(tmp / "state.pt", "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    if buffer is not None:
        buffer.dumps(tmp / "buffer")
    _fsync_dir(tmp)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    pointer_tmp = root / f".{LATEST}.tmp"
    pointer_tmp.write_text(name)
    os.replace(pointer_tmp, root / LATEST)
    _fsync_dir(root)
    ckpts = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    for old in ckpts[: max(len(ckpts) - keep, 0)]:
        if old.name != name:
            shutil.rmtree(old, ignore_errors=True)
    return final


def latest_checkpoint(root: str | Path) -> Path | None:
    """The folder the ``latest`` pointer names, or None when there is no checkpoint.

    Examples:
        >>> import tempfile
        >>> latest_checkpoint(tempfile.mkdtemp()) is None
        True
    """
    pointer = Path(root) / LATEST
    if not pointer.exists():
        return None
    path = Path(root) / pointer.read_text().strip()
    if not (path / "state.pt").exists():
        raise FileNotFoundError(
            f"checkpoint pointer {pointer} names {path}, which has no state.pt; "
            "the checkpoint folder was removed or edited by hand"
        )
    return path


def load_checkpoint(root: str | Path, buffer=None) -> tuple[dict[str, Any], Path]:
    """Load the latest checkpoint under ``root`` (and fill ``buffer`` from it).

    Raises:
        FileNotFoundError: when ``root`` holds no checkpoint.

    Examples:
        >>> import tempfile
        >>> load_checkpoint(tempfile.mkdtemp())  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        FileNotFoundError: no checkpoint under ...
    """
    path = latest_checkpoint(root)
    if path is None:
        raise FileNotFoundError(f"no checkpoint under {root} (expected a '{LATEST}' pointer file)")
    state = torch.load(path / "state.pt", weights_only=False)
    if buffer is not None and (path / "buffer").exists():
        buffer.loads(path / "buffer")
    return state, path
