"""Fixtures shared by the training tests."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict


def make_slice_batch(seed: int, batch: int, time: int, obs: int, act: int) -> TensorDict:
    """A ``[batch, time]`` slice batch as the replay buffer returns it: one episode per row, no padding."""
    g = torch.Generator().manual_seed(seed)
    is_init = torch.zeros(batch, time, 1, dtype=torch.bool)
    is_init[:, 0] = True
    flags = torch.zeros(batch, time, 1, dtype=torch.bool)
    return TensorDict(
        {
            "observation": torch.randn(batch, time, obs, generator=g),
            "action": torch.rand(batch, time, act, generator=g) * 2 - 1,
            "prev_action": torch.rand(batch, time, act, generator=g) * 2 - 1,
            "prev_reward": torch.randn(batch, time, 1, generator=g),
            "is_init": is_init,
            "next": {"reward": torch.randn(batch, time, 1, generator=g), "done": flags,
                     "terminated": flags.clone(), "truncated": flags.clone()},
            "collector": {"mask": torch.ones(batch, time, dtype=torch.bool)},
        },
        batch_size=[batch, time],
    )  # fmt: skip


@pytest.fixture
def slice_batch():
    """:func:`make_slice_batch`, for tests that build updates on synthetic slices."""
    return make_slice_batch
