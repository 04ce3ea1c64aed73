"""The non-finite guard: a diverging run stops with an error instead of training (and saving) NaNs.

After each update's loss computation the loss terms are checked, and before the
optimiser steps the gradients are; before each checkpoint the parameters are.
The first non-finite value raises :class:`NonFiniteError` naming the term (or
parameter) and the frame, so no non-finite checkpoint is ever written and the
last finite one is never rotated out. With ``skip=N`` up to ``N`` updates in a
row may be non-finite: each is dropped (no optimiser step, no target update)
and the run goes on; the ``N + 1``-th in a row stops it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable

import torch
from tensordict import TensorDictBase
from torch import nn

__all__ = ["NonFiniteError", "NonFiniteGuard"]


class NonFiniteError(FloatingPointError):
    """A loss term, gradient or parameter that is NaN or infinite.

    Examples:
        >>> import torch.nn as nn
        >>> layer = nn.Linear(2, 1)
        >>> _ = nn.init.constant_(layer.bias, float("inf"))
        >>> try:
        ...     NonFiniteGuard().check_parameters(layer)
        ... except NonFiniteError as err:
        ...     print(str(err).split(";")[0], isinstance(err, FloatingPointError))
        non-finite parameter bias (inf) at frame 0 True
    """


class _Skip(Exception):
    """Raised inside an update to abort it before anything changed."""


def _first_nonfinite(named: Iterable[tuple[str, torch.Tensor]]) -> tuple[str, torch.Tensor] | None:
    for name, value in named:
        if value is None or not torch.is_floating_point(value):
            continue
        if not bool(torch.isfinite(value).all()):
            return name, value
    return None


def _describe(value: torch.Tensor) -> str:
    if value.numel() == 1:
        return f"{value.item()}"
    bad = (~torch.isfinite(value)).sum().item()
    return f"{bad} of {value.numel()} entries non-finite"


class NonFiniteGuard:
    """Watches an agent's loss and optimiser; stops (or skips) on the first non-finite value.

    Keyword Args:
        skip: how many updates in a row may be non-finite and dropped before
            the run stops (0: stop at the first).

    Examples:
        >>> import torch
        >>> from torchrl_gruode.agents import make_agent
        >>> from torchrl_gruode.training.builders import Updater, make_optimizer
        >>> agent = make_agent(3, 1, hidden_size=8)
        >>> guard = NonFiniteGuard(skip=0)
        >>> guard.watch(agent.loss)
        >>> optimizer = make_optimizer(agent, lr=3e-4)
        >>> guard.watch_optimizer(optimizer)
        >>> guard.frames = 100
        >>> guard.check_parameters(agent.loss)  # finite: nothing happens
        >>> with torch.no_grad():
        ...     _ = next(agent.loss.parameters()).fill_(float("nan"))
        >>> guard.check_parameters(agent.loss)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchrl_gruode.training.guard.NonFiniteError: non-finite parameter log_alpha (nan) at frame 100; ...
    """

    def __init__(self, *, skip: int = 0):
        if skip < 0:
            raise ValueError(f"skip must be >= 0, got skip={skip}")
        self.skip = int(skip)
        self.frames = 0
        self.in_a_row = 0
        self.skipped = 0

    def _fail(self, what: str) -> None:
        """Skip the update (raise :class:`_Skip`) or stop (raise :class:`NonFiniteError`)."""
        self.in_a_row += 1
        if self.in_a_row > self.skip:
            raise NonFiniteError(
                f"{what} at frame {self.frames}; stopped after {self.in_a_row} non-finite update(s) "
                f"in a row (guard.skip_nonfinite={self.skip} may be skipped); no checkpoint is "
                "written with it (the last finite one, if any, is kept)"
            )
        self.skipped += 1
        raise _Skip(what)

    def watch(self, loss: nn.Module) -> None:
        """Wrap ``loss.losses`` so that a non-finite loss term aborts the update before its backward."""
        losses = loss.losses

        @functools.wraps(losses)
        def checked(*args, **kwargs) -> TensorDictBase:
            out = losses(*args, **kwargs)
            bad = _first_nonfinite((k, out[k]) for k in out.keys() if k.startswith("loss_"))
            if bad is not None:
                self._fail(f"non-finite {bad[0]}={_describe(bad[1])}")
            return out

        loss.losses = checked

    def watch_optimizer(self, optimizer: torch.optim.Optimizer) -> None:
        """Abort an update whose gradients are non-finite before the optimiser steps."""

        def pre_step(opt, args, kwargs):
            for group in opt.param_groups:
                named = ((f"{group.get('name', '?')}[{i}]", p.grad) for i, p in enumerate(group["params"]))
                bad = _first_nonfinite(named)
                if bad is not None:
                    self._fail(f"non-finite gradient of parameter group {bad[0]} ({_describe(bad[1])})")

        optimizer.register_step_pre_hook(pre_step)

    def step(self, update: Callable[[TensorDictBase], TensorDictBase], batch: TensorDictBase):
        """``update(batch)``'s metrics, or None when the update was non-finite and skipped.

        Examples:
            >>> guard = NonFiniteGuard(skip=1)
            >>> guard.step(lambda batch: guard._fail("non-finite loss_x=nan"), None)
            skipped a non-finite update at frame 0: non-finite loss_x=nan (1 in a row, at most 1)
            >>> guard.step(lambda batch: "metrics", None), guard.in_a_row
            ('metrics', 0)
        """
        try:
            metrics = update(batch)
        except _Skip as skipped:
            print(f"skipped a non-finite update at frame {self.frames}: {skipped} "
                  f"({self.in_a_row} in a row, at most {self.skip})")  # fmt: skip
            return None
        self.in_a_row = 0
        return metrics

    def check_parameters(self, module: nn.Module) -> None:
        """Raise :class:`NonFiniteError` naming the first non-finite parameter or buffer of ``module``."""
        named = [*module.named_parameters(), *module.named_buffers()]
        bad = _first_nonfinite(named)
        if bad is not None:
            raise NonFiniteError(
                f"non-finite parameter {bad[0]} ({_describe(bad[1])}) at frame {self.frames}; "
                "the checkpoint was not written, the last finite one is kept"
            )
