"""A resume that checks what it resumes.

* ``resume=true`` needs a checkpoint (an error otherwise), ``resume=auto``
  resumes when there is one and starts fresh when there is none, ``resume=false``
  refuses a run folder that already holds a checkpoint (it would be overwritten).
* The saved config is compared with the current one: only the keys of
  :data:`MAY_CHANGE` (budget, evaluation, logging, progress, checkpointing, the
  guard, learning rates, device) may differ; any other difference (sizes, env,
  algorithm, encoder, seed, ...) is one error listing each differing key.
* A changed learning rate reaches the restored optimiser's parameter groups.
* The CSV logs are cut back to the resumed frame, so no row is duplicated.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from torchrl_gruode.training.checkpoint import (
    CheckpointError,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
)
from torchrl_gruode.training.schema import upgrade_config

__all__ = [
    "MAY_CHANGE",
    "STATE_KEYS",
    "should_resume",
    "resume_checkpoint",
    "config_differences",
    "check_resumed_config",
    "keep_learning_rates",
    "truncate_logs",
]

#: Config keys (and key prefixes) a resumed run may change.
MAY_CHANGE = (
    "frames.total", "eval", "logger", "progress", "checkpoint", "log_every_updates", "resume",
    "guard", "optim.lr", "optim.encoder_lr", "optim.alpha_lr", "optim.decoder_lr", "device", "compile",
    "allocator",
)  # fmt: skip

#: What a training checkpoint's ``state.pt`` must hold.
STATE_KEYS = ("loss", "optimizer", "collector", "updates", "frames", "last_eval", "last_ckpt", "rng",
              "history", "config")  # fmt: skip


def should_resume(resume: bool | str, ckpt_dir: str | Path) -> bool:
    """Whether to resume from ``ckpt_dir``, given the ``resume`` option (``True``, ``False``, ``"auto"``).

    Raises:
        FileNotFoundError: ``resume=True`` and no checkpoint.
        FileExistsError: ``resume=False`` and a checkpoint is there (it would be overwritten).

    Examples:
        >>> import tempfile
        >>> should_resume("auto", tempfile.mkdtemp())
        False
        >>> should_resume(True, "no/such/run/checkpoints")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        FileNotFoundError: resume=true but there is no checkpoint under no/such/run/checkpoints...
    """
    if resume not in (True, False, "auto"):
        raise ValueError(f"resume={resume!r}; choose true, false or auto")
    found = latest_checkpoint(ckpt_dir) is not None or bool(list_checkpoints(ckpt_dir))
    if resume is True and not found:
        raise FileNotFoundError(
            f"resume=true but there is no checkpoint under {ckpt_dir}; give the run folder with "
            "hydra.run.dir=<run folder>, or use resume=auto to start fresh when there is none"
        )
    if resume is False and found:
        raise FileExistsError(
            f"{ckpt_dir} already holds a checkpoint and resume=false would overwrite it; "
            "pass resume=true (or auto) to continue that run, or choose another hydra.run.dir"
        )
    return found


def resume_checkpoint(cfg, ckpt_dir: str | Path, buffer=None) -> dict[str, Any] | None:
    """The checkpoint state to resume from (``buffer`` filled from it), or None for a fresh start.

    Applies :func:`should_resume`, loads the latest readable checkpoint (see
    :func:`~torchrl_gruode.training.checkpoint.load_checkpoint`), checks that it is a
    training checkpoint and that the config changes only keys of :data:`MAY_CHANGE`.

    Examples:
        >>> import tempfile
        >>> from omegaconf import OmegaConf
        >>> resume_checkpoint(OmegaConf.create({"resume": "auto"}), tempfile.mkdtemp()) is None
        True
    """
    if not should_resume(cfg.resume, ckpt_dir):
        return None
    state, path = load_checkpoint(ckpt_dir, buffer)
    for newer in list_checkpoints(ckpt_dir):  # unreadable ones, skipped: set aside, never rotated in
        if newer.name > path.name:
            newer.rename(newer.with_name(f".{newer.name}.unreadable"))
            print(f"set the unreadable checkpoint {newer.name} aside as .{newer.name}.unreadable")
    missing = [key for key in STATE_KEYS if key not in state]
    if missing:
        raise CheckpointError(f"{path / 'state.pt'} is not a training checkpoint: it lacks {missing}")
    saved = upgrade_config(state["config"])  # keys moved or added since it was written
    changes = check_resumed_config(saved, OmegaConf.to_container(cfg, resolve=True))
    print(f"resuming from {path}" + "".join(f"\n  changed: {c}" for c in changes))
    return state


def _flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out = {}
        for key, value in node.items():
            out.update(_flatten(value, f"{prefix}{key}."))
        return out if out or not prefix else {prefix[:-1]: {}}
    return {prefix[:-1]: node}


def _may_change(key: str) -> bool:
    return any(key == p or key.startswith(p + ".") for p in MAY_CHANGE)


def config_differences(saved: dict, current: dict) -> list[str]:
    """The keys (dotted) whose values differ between two plain config dicts, with both values.

    Examples:
        >>> config_differences({"seed": 0, "optim": {"lr": 1e-3}}, {"seed": 1, "optim": {"lr": 1e-3}})
        ['seed: 0 (saved) -> 1 (now)']
    """
    missing = object()
    a, b = _flatten(saved), _flatten(current)
    diffs = []
    for key in sorted(set(a) | set(b)):
        old, new = a.get(key, missing), b.get(key, missing)
        if old != new:
            show = lambda v: "<absent>" if v is missing else repr(v)  # noqa: E731
            diffs.append(f"{key}: {show(old)} (saved) -> {show(new)} (now)")
    return diffs


def check_resumed_config(saved: dict, current: dict) -> list[str]:
    """Raise when ``current`` changes a key a resumed run must keep; returns the allowed changes.

    Raises:
        ValueError: listing each differing key that is not in :data:`MAY_CHANGE`.

    Examples:
        >>> check_resumed_config({"frames": {"total": 10}}, {"frames": {"total": 20}})
        ['frames.total: 10 (saved) -> 20 (now)']
        >>> check_resumed_config({"seed": 0, "encoder": {"hidden_size": 8}},
        ...                      {"seed": 1, "encoder": {"hidden_size": 16}})
        Traceback (most recent call last):
        ...
        ValueError: cannot resume: the config differs from the checkpoint's in keys a resumed run must keep:
          encoder.hidden_size: 8 (saved) -> 16 (now)
          seed: 0 (saved) -> 1 (now)
        (only frames.total, eval, logger, progress, checkpoint, log_every_updates, resume, guard, optim.lr, optim.encoder_lr, optim.alpha_lr, optim.decoder_lr, device, compile, allocator may change)
    """
    diffs = config_differences(saved, current)
    bad = [d for d in diffs if not _may_change(d.split(":", 1)[0])]
    if bad:
        raise ValueError(
            "cannot resume: the config differs from the checkpoint's in keys a resumed run must keep:\n  "
            + "\n  ".join(bad)
            + f"\n(only {', '.join(MAY_CHANGE)} may change)"
        )
    return diffs


def keep_learning_rates(optimizer: torch.optim.Optimizer, state_dict: dict) -> dict[str, tuple[float, float]]:
    """Load ``state_dict`` into ``optimizer`` but keep its current (configured) learning rates.

    Returns the groups whose rate changed, ``{name: (saved, now)}``.

    Examples:
        >>> import torch
        >>> p = torch.nn.Parameter(torch.zeros(1))
        >>> saved = torch.optim.Adam([{"params": [p], "lr": 1e-3, "name": "actor"}]).state_dict()
        >>> opt = torch.optim.Adam([{"params": [p], "lr": 5e-4, "name": "actor"}])
        >>> keep_learning_rates(opt, saved), opt.param_groups[0]["lr"]
        ({'actor': (0.001, 0.0005)}, 0.0005)
    """
    rates = [group["lr"] for group in optimizer.param_groups]
    optimizer.load_state_dict(state_dict)
    changed = {}
    for i, (group, rate) in enumerate(zip(optimizer.param_groups, rates)):
        saved = group["lr"]
        group["lr"] = rate
        if saved != rate:
            changed[group.get("name", str(i))] = (saved, rate)
    return changed


def truncate_logs(log_dir: str | Path, frames: int, *, redo: tuple[str, ...] = ()) -> int:
    """Cut every CSV log under ``log_dir`` back to the rows logged at step ``<= frames``; returns rows cut.

    The rows are TorchRL ``CSVLogger`` lines ``step,value``. A resumed run logs
    the steps after its checkpoint again, so without the cut they would appear
    twice (a fresh start cuts back to ``frames=0``). Files whose path relative to
    ``log_dir`` starts with one of ``redo`` also lose their rows at ``frames``
    itself (the final evaluation, logged after the last checkpoint, runs again).
    An unterminated last line (a kill in the middle of a write) is dropped.

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> log = Path(tempfile.mkdtemp()) / "scalars" / "loss.csv"
        >>> log.parent.mkdir(); _ = log.write_text("100,1.0\\n200,2.0\\n300,3.0\\n")
        >>> truncate_logs(log.parent.parent, 200), log.read_text()
        (1, '100,1.0\\n200,2.0\\n')
        >>> truncate_logs(log.parent.parent, 200, redo=("scalars/",)), log.read_text()
        (1, '100,1.0\\n')
    """
    cut = 0
    log_dir = Path(log_dir)
    for path in sorted(log_dir.rglob("*.csv")):
        last = frames - 1 if path.relative_to(log_dir).as_posix().startswith(redo) and redo else frames
        lines = path.read_text().splitlines(keepends=True)
        kept = []
        for line in lines:
            if not line.endswith("\n"):
                continue
            step = line.split(",", 1)[0].strip()
            if step.lstrip("-").isdigit() and int(step) > last:
                continue
            kept.append(line)
        if len(kept) != len(lines):
            cut += len(lines) - len(kept)
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_text("".join(kept))
            tmp.replace(path)
    return cut
