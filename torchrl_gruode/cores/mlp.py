"""The ``"mlp"`` core: no memory, a Linear+ReLU of the current inputs (the Markovian baseline).

With the env's frame stacking it is TD3-FPOW, on the ``-F`` task the Oracle (both
are env options over this core, not cores of their own).
"""

from __future__ import annotations

from torch import nn

from torchrl_gruode.cores.base import Core, CoreSettings, register_core
from torchrl_gruode.cores.fast import transposed_linear

__all__ = ["MLPCore"]


@register_core("mlp")
class MLPCore(Core, nn.Sequential):
    """``Linear(E, H) + ReLU`` of the current step; no state.

    Examples:
        >>> import torch
        >>> core = MLPCore.build(4, 8, CoreSettings())
        >>> h, final = core.scan(torch.randn(2, 5, 4), is_init=torch.zeros(2, 5, 1, dtype=torch.bool))
        >>> h.shape, final, core.state_keys, hasattr(core, "make_tensordict_primer")
        (torch.Size([2, 5, 8]), (), [], False)
    """

    @classmethod
    def build(cls, input_size: int, hidden_size: int, settings: CoreSettings) -> MLPCore:
        """The Linear+ReLU (stored as ``core.0``, as before the registry)."""
        core = cls(nn.Linear(input_size, hidden_size), nn.ReLU())
        core.settings = settings
        return core

    def step(self, x, state=(), *, is_init=None, dt=None):
        """``relu(W x + b)``."""
        return nn.Sequential.forward(self, x), ()

    def scan(self, x, *, is_init, dt=None, h0=None, valid=None):
        """Every step at once."""
        return nn.Sequential.forward(self, x), ()

    def acting_weights(self, dry):
        """The transposed Linear."""
        lin = self[0]
        return [lin.weight, lin.bias], (None if dry else transposed_linear(lin, "core"))

    def acting_step(self, xp, x, state, weights, dt):
        """``relu(x W^T + b)`` on arrays."""
        return xp.relu(xp.addmm(weights["core_b"], x, weights["core_w"])), []
