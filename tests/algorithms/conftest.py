"""Fixtures shared by the algorithms' tests."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest


@pytest.fixture
def update_run():
    """A factory of the off-policy loop's ``TrainingRun`` for ``loop.update`` alone: ``agent``, an
    ``Updater`` with Adam at 3e-4, a guard that skips nothing, every update's metrics logged, and
    a buffer whose ``sample()`` is ``sample(k)`` for k = 0, 1, ... (a fresh batch per update)."""
    from torchrl_gruode.training import loop
    from torchrl_gruode.training.builders import Updater, make_optimizer
    from torchrl_gruode.training.guard import NonFiniteGuard

    def make(agent, sample):
        seeds = iter(range(10**6))
        return loop.TrainingRun(
            cfg=SimpleNamespace(log_every_updates=1), run_dir=Path("."), agent=agent,
            buffer=SimpleNamespace(sample=lambda: sample(next(seeds))),
            updater=Updater(agent, make_optimizer(agent, lr=3e-4)), guard=NonFiniteGuard(skip=0),
        )  # fmt: skip

    return make
