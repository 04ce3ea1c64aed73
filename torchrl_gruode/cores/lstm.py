"""The ``"lstm"`` core: TorchRL's :class:`~torchrl.modules.LSTMModule` (the recurrent baseline)."""

from __future__ import annotations

import torch
from torchrl.modules import LSTMModule

from torchrl_gruode import keys
from torchrl_gruode.cores.base import Core, CoreSettings, register_core
from torchrl_gruode.cores.gru import torch_rnn_scan, torch_rnn_step

__all__ = ["LSTMCore"]


@register_core("lstm")
class LSTMCore(LSTMModule, Core):
    """TorchRL's :class:`~torchrl.modules.LSTMModule` behind the :class:`~torchrl_gruode.cores.Core` interface.

    The state is ``(h, c)``, each ``[..., 1, H]``, under ``"<prefix>_state_h"`` and
    ``"<prefix>_state_c"``.

    Examples:
        >>> import torch
        >>> core = LSTMCore.build(4, 8, CoreSettings(prefix="actor"))
        >>> x, is_init = torch.randn(2, 5, 4), torch.zeros(2, 5, 1, dtype=torch.bool)
        >>> h, (hT, cT) = core.scan(x, is_init=is_init)
        >>> h1, _ = core.step(x[:, 0], (torch.zeros(2, 1, 8),) * 2, is_init=is_init[:, 0])
        >>> core.state_keys, torch.allclose(h[:, 0], h1, atol=1e-6)
        (['actor_state_h', 'actor_state_c'], True)
    """

    state_names = ("state_h", "state_c")

    @classmethod
    def build(cls, input_size: int, hidden_size: int, settings: CoreSettings) -> LSTMCore:
        """TorchRL's module with the encoder's keys."""
        h, c = (settings.state_key(n) for n in cls.state_names)
        core = cls(
            input_size, hidden_size, in_keys=[settings.input_key, h, c, keys.IS_INIT],
            out_keys=[settings.output_key, ("next", h), ("next", c)],
        )  # fmt: skip
        core.settings = settings
        return core

    def step(self, x, state, *, is_init=None, dt=None):
        """One step of the LSTM (``dt`` is not used)."""
        return torch_rnn_step(self, self.lstm, x, state, is_init)

    def scan(self, x, *, is_init, dt=None, h0=None, valid=None):
        """The window in one call (runs through padding, which only matters inside a sequence)."""
        return torch_rnn_scan(self, self.lstm, x, is_init, h0)

    def acting_weights(self, dry):
        """The stacked gate weights ``[W_ih, W_hh]^T`` and summed biases."""
        m = self.lstm
        sources = [m.weight_ih_l0, m.weight_hh_l0, m.bias_ih_l0, m.bias_hh_l0]
        if dry:
            return sources, None
        w_ih, w_hh, b_ih, b_hh = (t.detach() for t in sources)
        return sources, {"rnn_w": torch.cat([w_ih, w_hh], 1).t().contiguous(), "rnn_b": b_ih + b_hh}

    def acting_step(self, xp, x, state, weights, dt):
        """One LSTM cell step on arrays."""
        g = xp.addmm(weights["rnn_b"], xp.cat([x, state[0]]), weights["rnn_w"])
        H = state[0].shape[-1]
        i, f, o = (xp.sigmoid(g[:, k * H : (k + 1) * H]) for k in (0, 1, 3))
        c = f * state[1] + i * xp.tanh(g[:, 2 * H : 3 * H])
        h = o * xp.tanh(c)
        return h, [h, c]
