"""The ``"gru"`` core: TorchRL's :class:`~torchrl.modules.GRUModule` (the recurrent baseline)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import Tensor
from torchrl.modules import GRUModule, set_recurrent_mode

from torchrl_gruode import keys
from torchrl_gruode.cores.base import Core, CoreSettings, register_core
from torchrl_gruode.cores.fast import gru_gate_step, gru_gate_weights

__all__ = ["GRUCore"]


def torch_rnn_step(core: Core, rnn, x: Tensor, state, is_init) -> tuple[Tensor, tuple[Tensor, ...]]:
    """One step of a ``torch.nn.GRU``/``LSTM`` from states stored as ``[..., layers, H]``.

    ``state`` None starts from zeros; where ``is_init`` is set the stored state is zeroed first.

    Examples:
        >>> core = GRUCore.build(4, 8, CoreSettings(prefix="actor"))
        >>> x = torch.randn(3, 4)
        >>> out, (state,) = torch_rnn_step(core, core.gru, x, (torch.zeros(3, 1, 8),), None)
        >>> out.shape, state.shape
        (torch.Size([3, 8]), torch.Size([3, 1, 8]))
        >>> reset = torch.ones(3, 1, dtype=torch.bool)  # episode starts: the stored state is ignored
        >>> torch.allclose(torch_rnn_step(core, core.gru, x, (torch.randn(3, 1, 8),), reset)[0], out)
        True
    """
    batch = x.shape[:-1]
    lstm = len(core.state_names) == 2
    if state is None:
        out, hT = rnn(x.reshape(-1, 1, x.shape[-1]))
        hT = hT if lstm else (hT,)
        states = tuple(s.transpose(0, 1).reshape(*batch, *s.shape[::2]) for s in hT)
        return out.reshape(*batch, out.shape[-1]), states
    # the primer stores [..., layers, H]; torch wants [layers, N, H]
    hx = [p.reshape(-1, *p.shape[-2:]) for p in state]
    if is_init is not None:
        hx = [torch.where(is_init.reshape(-1, 1, 1), 0.0, p) for p in hx]
    hx = [p.transpose(0, 1) for p in hx]
    out, hT = rnn(x.reshape(-1, 1, x.shape[-1]), tuple(hx) if lstm else hx[0])
    hT = hT if lstm else (hT,)
    states = tuple(s.transpose(0, 1).reshape(p.shape) for s, p in zip(hT, state))
    return out.reshape(*batch, out.shape[-1]), states


def torch_rnn_scan(core: Core, rnn, x: Tensor, is_init: Tensor, h0) -> tuple[Tensor, tuple[Tensor, ...]]:
    """A ``[B, T]`` window of a TorchRL RNN module: cuDNN-style whole-sequence call when no
    episode starts inside it, else TorchRL's module (which splits and pads at resets).

    Examples:
        >>> core = GRUCore.build(4, 8, CoreSettings(prefix="actor"))
        >>> x, is_init = torch.randn(2, 5, 4), torch.zeros(2, 5, 1, dtype=torch.bool)
        >>> whole, (hT,) = torch_rnn_scan(core, core.gru, x, is_init, None)
        >>> is_init[:, 3] = True  # an episode starts at step 3: the state restarts from zeros there
        >>> split, _ = torch_rnn_scan(core, core.gru, x, is_init, None)
        >>> fresh = torch_rnn_step(core, core.gru, x[:, 3], None, None)[0]
        >>> torch.allclose(split[:, :3], whole[:, :3], atol=1e-6), torch.allclose(split[:, 3], fresh, atol=1e-6)
        (True, True)
    """
    lstm = len(core.state_names) == 2
    if bool(is_init[:, 1:].any()):
        sub = TensorDict(
            {keys.IS_INIT: is_init, core.settings.input_key: x}, batch_size=x.shape[:2]
        )
        for key, value in zip(core.state_keys, h0 or ()):
            stored = torch.zeros(*x.shape[:2], *value.shape[1:], dtype=value.dtype, device=value.device)
            stored[:, 0] = value
            sub.set(key, stored)
        with set_recurrent_mode(True):
            sub = core(sub)
        final = tuple(sub.get(("next", k))[:, -1] for k in core.state_keys)
        return sub.get(core.settings.output_key), final
    if h0 is None:
        hx = None
    else:  # [B, layers, H] as the primer stores it -> torch's [layers, B, H]
        hx = tuple(s.transpose(0, 1).contiguous() for s in h0)
        hx = hx if lstm else hx[0]
    out, hT = rnn(x, hx)
    hT = hT if lstm else (hT,)
    return out, tuple(s.transpose(0, 1) for s in hT)


@register_core("gru")
class GRUCore(GRUModule, Core):
    """TorchRL's :class:`~torchrl.modules.GRUModule` behind the :class:`~torchrl_gruode.cores.Core` interface.

    The state is ``[..., 1, H]`` under ``"<prefix>_state"``.

    Examples:
        >>> import torch
        >>> core = GRUCore.build(4, 8, CoreSettings(prefix="critic"))
        >>> x, is_init = torch.randn(2, 5, 4), torch.zeros(2, 5, 1, dtype=torch.bool)
        >>> h, (hT,) = core.scan(x, is_init=is_init)
        >>> h1, (s1,) = core.step(x[:, 0], (torch.zeros(2, 1, 8),), is_init=is_init[:, 0])
        >>> core.state_keys, hT.shape, torch.allclose(h[:, 0], h1, atol=1e-6)
        (['critic_state'], torch.Size([2, 1, 8]), True)
    """

    state_names = ("state",)

    @classmethod
    def build(cls, input_size: int, hidden_size: int, settings: CoreSettings) -> GRUCore:
        """TorchRL's module with the encoder's keys."""
        state = settings.state_key("state")
        core = cls(
            input_size, hidden_size, in_keys=[settings.input_key, state, keys.IS_INIT],
            out_keys=[settings.output_key, ("next", state)],
        )  # fmt: skip
        core.settings = settings
        return core

    def step(self, x, state, *, is_init=None, dt=None):
        """One step of the GRU (``dt`` is not used)."""
        return torch_rnn_step(self, self.gru, x, state, is_init)

    def scan(self, x, *, is_init, dt=None, h0=None, valid=None):
        """The window in one call (runs through padding, which only matters inside a sequence)."""
        return torch_rnn_scan(self, self.gru, x, is_init, h0)

    def acting_weights(self, dry):
        """The gates packed for one product of ``[x, h]``."""
        m = self.gru
        sources = [m.weight_ih_l0, m.weight_hh_l0, m.bias_ih_l0, m.bias_hh_l0]
        return sources, (None if dry else gru_gate_weights(*sources))

    def acting_step(self, xp, x, state, weights, dt):
        """One GRU cell step on arrays."""
        h = gru_gate_step(xp, x, state[0], weights)
        return h, [h]
