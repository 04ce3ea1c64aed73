"""The Gaussian policy output of the PPO code bases (ikostrikov's, VariBAD's ``DiagGaussian``).

A mean per action from the network, optionally squashed by ``tanh`` *before* sampling
(VariBAD's ``norm_actions_pre_sampling``), and a standard deviation that is a learned
parameter, the same for every input (``log_std``, initialised at ``log(init_std)``, floored
at ``min_std``). The policy samples a plain Normal around that mean: the action is not
bounded (the env clips it), and its log-probability and entropy are the Normal's, in closed
form. TorchRL's ``IndependentNormal`` is that distribution (``tanh_loc=False``: the squash,
when asked for, is applied here, once).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from torchrl_gruode.argcheck import check

__all__ = ["DiagGaussianParams"]


class DiagGaussianParams(nn.Module):
    """``(loc, scale)`` of a state-independent-std Gaussian from the network's output ``x``.

    ``loc = tanh(x)`` with ``squash_mean`` (else ``x``); ``scale = max(exp(log_std), min_std)``
    broadcast to ``loc``'s shape.

    Args:
        action_size: the number of action dimensions (the size of ``log_std``).

    Keyword Args:
        squash_mean: squash the mean into ``[-1, 1]`` before sampling.
        init_std: the initial standard deviation (> 0; VariBAD's ``policy_init_std``, 1.0).
        min_std: the floor of the standard deviation (VariBAD's 1e-6).

    Examples:
        >>> import torch
        >>> params = DiagGaussianParams(2, squash_mean=True, init_std=0.5)
        >>> loc, scale = params(torch.tensor([[0.0, 100.0]]))
        >>> loc.tolist(), scale.tolist()
        ([[0.0, 1.0]], [[0.5, 0.5]])
        >>> DiagGaussianParams(2, init_std=0.0)
        Traceback (most recent call last):
        ...
        ValueError: init_std must be a number > 0, got init_std=0.0
    """

    def __init__(self, action_size: int, *, squash_mean: bool = False, init_std: float = 1.0, min_std: float = 1e-6):
        super().__init__()
        number = isinstance(init_std, int | float) and not isinstance(init_std, bool)
        check(init_std, "init_std", "a number > 0", number and init_std > 0)
        check(min_std, "min_std", "a number in [0, init_std)", isinstance(min_std, int | float) and 0 <= min_std < init_std)
        self.squash_mean = bool(squash_mean)
        self.min_std = float(min_std)
        self.log_std = nn.Parameter(torch.full((action_size,), math.log(init_std)))

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        loc = x.tanh() if self.squash_mean else x
        scale = self.log_std.exp().clamp_min(self.min_std).to(loc.dtype)
        return loc, scale.expand_as(loc)
