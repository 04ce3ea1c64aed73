"""The ``"gruode"`` core: :class:`~torchrl_gruode.modules.GRUODEModule` (the paper's method).

A GRU cell updates the state at each observation, then an ODE solve carries it
over the interval ``dt`` (3 Euler steps of ``dt / 3`` in the code the paper runs).
"""

from __future__ import annotations

import torch

from torchrl_gruode.cores.base import Core, CoreSettings, register_core
from torchrl_gruode.cores.fast import gru_gate_step, gru_gate_weights, transposed_linear, via_torch
from torchrl_gruode.modules.gruode import GRUODEModule, ODEFunc

__all__ = ["GRUODECore"]


@register_core("gruode")
class GRUODECore(GRUODEModule, Core):
    """:class:`~torchrl_gruode.modules.GRUODEModule` behind the :class:`~torchrl_gruode.cores.Core` interface.

    The state is stored flat, ``[..., H]``, under ``"<prefix>_state"``. The step is
    the cell's own (:meth:`GRUODECell.forward <torchrl_gruode.modules.GRUODECell.forward>`:
    ``flow(jump(x, h), dt)``); :meth:`interval` (the module's) reads and validates
    ``dt`` once, and :meth:`step` and :meth:`scan` take it as it returns it.

    Examples:
        >>> import torch
        >>> core = GRUODECore.build(4, 8, CoreSettings(prefix="actor", steps=2))
        >>> x, is_init = torch.randn(2, 5, 4), torch.zeros(2, 5, 1, dtype=torch.bool)
        >>> h, (hT,) = core.scan(x, is_init=is_init)
        >>> h1, (s1,) = core.step(x[:, 0], (torch.zeros(2, 8),), is_init=is_init[:, 0])
        >>> core.state_keys, h.shape, torch.allclose(h[:, 0], h1, atol=1e-6)
        (['actor_state'], torch.Size([2, 5, 8]), True)
    """

    state_names = ("state",)

    @classmethod
    def build(cls, input_size: int, hidden_size: int, settings: CoreSettings) -> GRUODECore:
        """The module the encoder runs, with the agents' initial state and a flat state."""
        state = settings.state_key("state")
        core = cls(
            input_size, hidden_size, method=settings.method, steps=settings.steps, dt=settings.dt,
            dt_key=settings.dt_key, in_keys=[settings.input_key, state],
            out_keys=[settings.output_key, ("next", state)],
            initial_state=settings.initial_state, flat_state=True,
        )  # fmt: skip
        core.settings = settings
        return core

    def step(self, x, state, *, is_init=None, dt=None):
        """One GRU update then one ODE solve over ``dt`` (as :meth:`interval` returns it)."""
        prev = state[0] if state else x.new_zeros(*x.shape[:-1], self.hidden_size)
        if is_init is not None:
            prev = torch.where(is_init, 0.0, prev)
        h = self.cell(x, prev, self.dt if dt is None else dt, check=False)
        return h, (h,)

    def scan(self, x, *, is_init, dt=None, h0=None, valid=None):
        """The whole window through the cell's sequence path (the fused scan where it applies)."""
        dt = self.dt if dt is None else dt
        if h0 is not None:
            (h0,) = h0
            is_init = is_init.clone()
            is_init[:, 0] = False  # the given state is the state at the start
        h = self.cell.forward_sequence(x, dt, h0=h0, is_init=is_init, valid=valid, check=False)
        return h, (h[:, -1],)

    # ------------------------------------------------------ acting fast path
    @property
    def _default_ode(self) -> bool:
        return type(self.cell.ode_func) is ODEFunc

    def acting_weights(self, dry):
        """The GRU gates packed for one product, and the default ODE function's layers."""
        g = self.cell.gru_cell
        sources = [g.weight_ih, g.weight_hh, g.bias_ih, g.bias_hh]
        f = self.cell.ode_func
        if self._default_ode:
            sources += [f.lin1.weight, f.lin1.bias, f.lin2.weight, f.lin2.bias]
        if dry:
            return sources, None
        values = gru_gate_weights(*sources[:4])
        if self._default_ode:
            values.update(transposed_linear(f.lin1, "ode1"))
            values.update(transposed_linear(f.lin2, "ode2"))
        return sources, values

    def acting_step(self, xp, x, state, weights, dt):
        """The GRU update on arrays, then the cell's own :meth:`flow
        <torchrl_gruode.modules.GRUODECell.flow>` (its solver and sub-steps): on the arrays
        with the default ODE function and a solver that runs on arrays, else through torch."""
        h = gru_gate_step(xp, x, state[0], weights)
        cell = self.cell
        if "ode1_w" in weights and cell.solver.supports_arrays:
            w1, b1 = weights["ode1_w"], weights["ode1_b"]
            w2, b2 = weights["ode2_w"], weights["ode2_b"]
            h = cell.flow(h, dt, field=lambda y: ODEFunc.apply_transposed(xp, y, w1, b1, w2, b2))
        elif isinstance(dt, float):
            h = via_torch(xp, lambda y: cell.flow(y, dt), h)
        else:
            h = via_torch(xp, cell.flow, h, dt)
        return h, [h]
