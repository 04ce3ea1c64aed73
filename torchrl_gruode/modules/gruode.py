"""The GRU-ODE recurrent core: a GRU cell step, then an ODE solve over the interval.

``h~_t = GRUCell(x_t, h_{t-1})``, ``h_t = ODESolve(f_theta, h~_t, dt_t)`` (paper
Eq. 3 and Algorithm 1). :class:`GRUODECell` is the math on plain tensors;
:class:`GRUODEModule` is its TensorDict wrapper, a drop-in where TorchRL's
:class:`~torchrl.modules.GRUModule` goes (primer, ``is_init`` resets,
``set_recurrent_mode``).
"""

from __future__ import annotations

import warnings
from contextlib import nullcontext
from typing import Literal

import torch
from tensordict import TensorDictBase, unravel_key, unravel_key_list
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.data import Unbounded
from torchrl.modules import recurrent_mode as _global_recurrent_mode

from torchrl_gruode import keys
from torchrl_gruode.argcheck import positive_int
from torchrl_gruode.modules._gruode_scan import gruode_euler_scan
from torchrl_gruode.modules._threads import single_thread
from torchrl_gruode.ode import DEFAULT_DT, check_dt, check_steps, get_solver, step_size, tracing

__all__ = ["ODEFunc", "GRUODECell", "GRUODEModule", "MissingKeyError"]


class MissingKeyError(KeyError):
    """A key a module needs is absent; the message says how to provide it.

    Examples:
        >>> str(MissingKeyError("add the primer"))
        'add the primer'
    """

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def _check_sizes(*, ode_hidden_size: int | None = None, **sizes) -> None:
    """Raise a ``ValueError`` naming the first size that is not an ``int >= 1``
    (``ode_hidden_size``: None or an ``int >= 1``).

    Examples:
        >>> _check_sizes(input_size=3, hidden_size=8, ode_hidden_size=None)
        >>> _check_sizes(input_size=3, hidden_size=0)
        Traceback (most recent call last):
        ...
        ValueError: hidden_size must be an int >= 1, got hidden_size=0
    """
    for name, value in sizes.items():
        positive_int(value, name)
    if ode_hidden_size is not None:
        positive_int(ode_hidden_size, "ode_hidden_size")


class ODEFunc(nn.Module):
    """The default vector field ``f_theta: h -> dh/dt``, Linear-Tanh-Linear.

    Args:
        hidden_size: size of the hidden state ``h``.
        ode_hidden_size: width of the inner layer (defaults to ``hidden_size``,
            as the paper's code).

    Examples:
        >>> import torch
        >>> f = ODEFunc(8)
        >>> f(torch.zeros(2, 8)).shape
        torch.Size([2, 8])
    """

    def __init__(self, hidden_size: int, ode_hidden_size: int | None = None):
        super().__init__()
        _check_sizes(hidden_size=hidden_size, ode_hidden_size=ode_hidden_size)
        inner = hidden_size if ode_hidden_size is None else ode_hidden_size
        self.lin1 = nn.Linear(hidden_size, inner)
        self.lin2 = nn.Linear(inner, hidden_size)

    def forward(self, h: Tensor) -> Tensor:
        return self.lin2(torch.tanh(self.lin1(h)))

    @staticmethod
    def apply_transposed(xp, y, w1_t, b1, w2_t, b2):
        """:meth:`forward` as two direct products on 2-D arrays of ``xp``, with the
        weights given transposed: ``tanh(y W1^T + b1) W2^T + b2``.

        ``xp`` is the acting path's array ops (:mod:`torchrl_gruode.cores.fast`, NumPy
        on the CPU, with the weights transposed once when they change) or ``torch``;
        checked against :meth:`forward` in the tests. The cell's own fast path is
        :meth:`field` (``F.linear``, as the modules, with no transposes per call).

        Examples:
            >>> import torch
            >>> f, y = ODEFunc(4), torch.randn(3, 4)
            >>> out = ODEFunc.apply_transposed(torch, y, f.lin1.weight.t(), f.lin1.bias,
            ...                                f.lin2.weight.t(), f.lin2.bias)
            >>> torch.equal(out, f(y))
            True
        """
        return xp.addmm(b2, xp.tanh(xp.addmm(b1, y, w1_t)), w2_t)

    def field(self):
        """:meth:`forward` for 2-D inputs as a closure of direct calls (no module-call
        overhead: about half of a batch-1 step), on the current weights.

        Examples:
            >>> import torch
            >>> f, y = ODEFunc(4), torch.randn(2, 4)
            >>> torch.equal(f.field()(y), f(y))
            True
        """
        # the module and parameter dicts directly (what functional_call and
        # TensorDict.to_module swap): nn.Module.__getattr__ costs about 0.7 us a lookup,
        # several per batch-1 step
        p1, p2 = self._modules["lin1"]._parameters, self._modules["lin2"]._parameters
        w1, b1, w2, b2 = p1["weight"], p1["bias"], p2["weight"], p2["bias"]
        linear = nn.functional.linear
        return lambda y: linear(torch.tanh(linear(y, w1, b1)), w2, b2)


def _broadcasts(shape: tuple[int, ...], to: tuple[int, ...]) -> bool:
    """Whether ``shape`` broadcasts to ``to`` (without growing it)."""
    return len(shape) <= len(to) and all(s in (1, t) for s, t in zip(reversed(shape), reversed(to)))


def _check_last_dim(name: str, tensor: Tensor, expected: int) -> None:
    if tensor.shape[-1] != expected:
        raise ValueError(
            f"GRUODECell expected {name} with last dimension {expected}, "
            f"got shape {tuple(tensor.shape)} (last dimension {tensor.shape[-1]})"
        )


def _fill_missing_extra_state(module, state_dict, prefix, *args) -> None:
    """Load-state-dict pre-hook: a state dict saved before the settings were stored
    (no ``_extra_state``) loads as it did, unchecked."""
    key = prefix + "_extra_state"
    if key not in state_dict:
        state_dict[key] = module.get_extra_state()


class GRUODECell(nn.Module):
    """One GRU-ODE step on tensors: ``h_next = ODESolve(f, GRUCell(x, h), dt)``.

    Args:
        input_size: features of ``x``.
        hidden_size: features of ``h``.

    Keyword Args:
        method: solver name, a key of :data:`torchrl_gruode.ode.SOLVERS`.
        steps: solver sub-steps per interval (3, as the code the paper runs: three
            Euler steps of ``dt / 3``).
        ode_hidden_size: inner width of the default :class:`ODEFunc`.
        bias: whether the GRU cell has biases (as ``nn.GRUCell``).
        fused: take the fused scan where it applies (``False``: the reference
            autograd loop).
        device: where the parameters live.

    ``method`` and ``steps`` are saved in the state dict (``_extra_state``) and
    checked when one is loaded: loading the weights of a cell built with other
    solver settings raises instead of silently changing its outputs.

    Attributes:
        gru_cell (nn.GRUCell): the discrete update.
        ode_func (nn.Module): the vector field ``h -> dh/dt``; replace it with any
            module of the same signature.

    The step is written once: :meth:`forward` is :meth:`jump` (the GRU update at an
    observation) then :meth:`flow` (the solver over ``dt``); the acting fast path
    runs the same :meth:`flow` on arrays. :meth:`forward` takes any leading batch
    dims; :meth:`forward_sequence` runs a whole ``[B, T]`` sequence with resets and
    padding. With the default ``ODEFunc`` and a solver the fused scan can run
    (:meth:`~torchrl_gruode.ode.Solver.fused_scan_steps`: Euler) the sequence runs
    through a fused scan with a hand-written backward (see ``_gruode_scan.py``);
    otherwise it loops over :meth:`forward` under autograd (the reference path,
    ``fused=False``).

    Examples:
        >>> import torch
        >>> cell = GRUODECell(3, 16, method="rk4", steps=2)
        >>> x, h = torch.randn(4, 7, 3), torch.zeros(4, 7, 16)
        >>> cell(x, h, dt=0.1).shape
        torch.Size([4, 7, 16])
        >>> cell(torch.randn(4, 5), torch.zeros(4, 16), 0.1)
        Traceback (most recent call last):
        ...
        ValueError: GRUODECell expected x with last dimension 3, got shape (4, 5) (last dimension 5)
    """

    def __init__(
        self,
        input_size: int,
        hidden_size: int,
        *,
        method: str = "euler",
        steps: int = 3,
        ode_hidden_size: int | None = None,
        bias: bool = True,
        fused: bool = True,
        device: torch.device | str | None = None,
    ):
        super().__init__()
        _check_sizes(
            input_size=input_size, hidden_size=hidden_size, ode_hidden_size=ode_hidden_size
        )
        self.solver = get_solver(method)
        check_steps(steps)
        self.input_size = input_size
        self.hidden_size = hidden_size
        self.method = method
        self.steps = steps
        self.gru_cell = nn.GRUCell(input_size, hidden_size, bias=bias, device=device)
        self.ode_func = ODEFunc(hidden_size, ode_hidden_size).to(device)
        self.fused = fused
        self._register_load_state_dict_pre_hook(_fill_missing_extra_state, with_module=True)

    def extra_repr(self) -> str:
        return f"method={self.method!r}, steps={self.steps}"

    def get_extra_state(self) -> dict:
        """The solver settings saved with the weights: ``{"method", "steps"}``."""
        return {"method": self.method, "steps": self.steps}

    def set_extra_state(self, state: dict) -> None:
        """Check that loaded weights were trained with this cell's solver settings.

        Examples:
            >>> a, b = GRUODECell(2, 4, steps=3), GRUODECell(2, 4, steps=1)
            >>> b.load_state_dict(a.state_dict())
            Traceback (most recent call last):
            ...
            ValueError: the state dict was saved by a GRUODECell with method='euler', steps=3; this one has method='euler', steps=1: build it with the same settings
        """
        saved = (state.get("method", self.method), state.get("steps", self.steps))
        if saved != (self.method, self.steps):
            raise ValueError(
                f"the state dict was saved by a GRUODECell with method={saved[0]!r}, "
                f"steps={saved[1]}; this one has method={self.method!r}, steps={self.steps}: "
                "build it with the same settings"
            )

    def check_interval(self, dt: float | Tensor, batch: tuple[int, ...]) -> float | Tensor:
        """Validate an interval for a ``batch`` of states: shape ``[*batch, 1]`` (or
        broadcastable to it; a float for all) and values (:func:`~torchrl_gruode.ode.check_dt`).

        Examples:
            >>> import torch
            >>> GRUODECell(2, 4).check_interval(torch.ones(3, 2), (3,))
            Traceback (most recent call last):
            ...
            ValueError: GRUODECell expected dt of shape [3, 1] (one interval per sample; a float for all), got shape [3, 2]
        """
        if isinstance(dt, Tensor) and dt.dim() and (
            dt.shape[-1] != 1 or not _broadcasts(dt.shape[:-1], tuple(batch))
        ):
            raise ValueError(
                f"GRUODECell expected dt of shape {[*batch, 1]} (one interval per sample; "
                f"a float for all), got shape {list(dt.shape)}"
            )
        return check_dt(dt)

    @property
    def _functional(self) -> bool:
        """Whether the default cell runs as direct functional calls (``fused=False``: the
        modules, the reference path)."""
        return self.fused and type(self._modules["ode_func"]) is ODEFunc  # see ODEFunc.field

    def jump(self, x: Tensor, h: Tensor) -> Tensor:
        """The GRU update at an observation, ``h~ = GRUCell(x, h)`` (``[N, *]`` or unbatched).

        Examples:
            >>> import torch
            >>> cell, x, h = GRUODECell(2, 4), torch.randn(3, 2), torch.randn(3, 4)
            >>> torch.equal(cell.jump(x, h), cell.gru_cell(x, h))
            True
        """
        if self._functional and h.dim() == 2:  # torch.gru_cell is what nn.GRUCell calls
            p = self._modules["gru_cell"]._parameters  # see ODEFunc.field
            return torch.gru_cell(x, h, p["weight_ih"], p["weight_hh"], p["bias_ih"], p["bias_hh"])
        return self.gru_cell(x, h)

    def flow(self, h: Tensor, dt: float | Tensor, *, field=None) -> Tensor:
        """The ODE solve of ``h`` over ``dt`` with this cell's solver and sub-steps.

        ``dt`` is not checked here (the entry points did). ``field`` replaces the
        vector field by the same function on other arrays (the acting path's NumPy
        arrays); by default it is :attr:`ode_func` (as direct calls for the default
        ``ODEFunc``).

        Examples:
            >>> import torch
            >>> from torchrl_gruode.ode import odesolve
            >>> cell, h = GRUODECell(2, 4, method="rk4", steps=2), torch.randn(3, 4)
            >>> ref = odesolve(cell.ode_func, h, 0.1, method="rk4", steps=2)
            >>> torch.allclose(cell.flow(h, 0.1), ref)
            True
        """
        if field is None:
            f = self._modules["ode_func"]  # see ODEFunc.field
            field = f.field() if self._functional and h.dim() == 2 else f
        return self.solver.solve(field, h, dt, steps=self.steps)

    def forward(self, x: Tensor, h: Tensor, dt: float | Tensor, *, check: bool = True) -> Tensor:
        """One GRU-ODE step, ``flow(jump(x, h), dt)``, on any leading batch dims.

        ``check=False`` skips the interval's checks (shape and values), for callers
        that validated it once at their own entry.
        """
        _check_last_dim("x", x, self.input_size)
        _check_last_dim("h", h, self.hidden_size)
        if check:
            dt = self.check_interval(dt, h.shape[:-1])
        return self._step(x, h, dt)

    def _step(self, x: Tensor, h: Tensor, dt: float | Tensor) -> Tensor:
        """:meth:`forward` without its checks and module-call overhead, for callers
        that checked the inputs themselves (:class:`GRUODEModule`'s batch-1 steps)."""
        if x.dim() > 2 or h.dim() > 2:  # any leading dims: one flat batch
            batch = h.shape[:-1]
            x = x.expand(*batch, self.input_size).reshape(-1, self.input_size)
            if isinstance(dt, Tensor) and dt.dim():
                dt = dt.expand(*batch, 1).reshape(-1, 1)
            return self.flow(self.jump(x, h.reshape(-1, self.hidden_size)), dt).reshape(h.shape)
        return self.flow(self.jump(x, h), dt)

    @property
    def uses_fused_scan(self) -> bool:
        """Whether :meth:`forward_sequence` takes the fused scan: the default ``ODEFunc``,
        ``fused=True`` and a solver that declares it
        (:meth:`~torchrl_gruode.ode.Solver.fused_scan_steps`)."""
        return self._functional and self.solver.fused_scan_steps(self.steps) is not None

    def forward_sequence(
        self,
        x: Tensor,
        dt: float | Tensor,
        *,
        h0: Tensor | None = None,
        is_init: Tensor | None = None,
        valid: Tensor | None = None,
        check: bool = True,
        h_reset: Tensor | None = None,
    ) -> Tensor:
        """Run ``T`` steps over ``x`` of shape ``[B, T, input_size]``.

        Args:
            x: inputs, ``[B, T, input_size]``.
            dt: a float, or per-step intervals ``[B, T, 1]``.
            h0: the state before the first step, ``[B, H]`` (zeros if ``None``).
            is_init: ``[B, T, 1]`` bool; the state is reset to zero before every
                step where it is True (the first step included).
            valid: ``[B, T]`` or ``[B, T, 1]`` bool; False marks padded steps,
                which leave the state unchanged.
            h_reset: ``[B, T, H]``, the state a reset at step ``t`` starts from
                (zeros if ``None``; TorchRL's recurrent modules read the stored
                state there).
            check: validate ``dt`` (shape; finite, >= 0, skipped where traced by
                ``torch.compile`` or transformed by ``torch.func``, whose graphs cannot
                branch on values); ``False`` for callers that validated it.

        Returns:
            The states after each step, ``[B, T, H]``.

        Examples:
            >>> import torch
            >>> cell = GRUODECell(3, 8)
            >>> x = torch.randn(2, 5, 3)
            >>> hs = cell.forward_sequence(x, 0.1)
            >>> h = torch.zeros(2, 8)
            >>> for t in range(5):
            ...     h = cell(x[:, t], h, 0.1)
            >>> torch.allclose(hs[:, -1], h, atol=1e-6)
            True
        """
        if x.dim() != 3:
            raise ValueError(
                f"forward_sequence expects x of shape [B, T, {self.input_size}], "
                f"got {tuple(x.shape)}"
            )
        _check_last_dim("x", x, self.input_size)
        B, T, _ = x.shape
        if check:
            if isinstance(dt, Tensor) and dt.dim():
                if dt.shape[-1] != 1 or not _broadcasts(dt.shape[:-1], (B, T)):
                    raise ValueError(
                        f"forward_sequence expected dt of shape [{B}, {T}, 1] (one interval per "
                        f"step; a float for all), got shape {list(dt.shape)}"
                    )
            check_dt(dt)
        if h0 is None:
            h0 = x.new_zeros(B, self.hidden_size)
        else:
            _check_last_dim("h0", h0, self.hidden_size)
        if valid is not None and valid.dim() == 2:
            valid = valid.unsqueeze(-1)
        if isinstance(dt, Tensor):
            dt = dt.expand(B, T, 1)
        dt_requires_grad = isinstance(dt, Tensor) and dt.requires_grad
        if h_reset is not None:
            _check_last_dim("h_reset", h_reset, self.hidden_size)
            if is_init is None:
                h_reset = None
        if self.uses_fused_scan and not dt_requires_grad:
            return self._fused_sequence(x, dt, h0, is_init, valid, h_reset)
        return self._loop_sequence(x, dt, h0, is_init, valid, h_reset)

    def _fused_sequence(self, x, dt, h0, is_init, valid, h_reset=None) -> Tensor:
        cell = self.gru_cell
        xw = nn.functional.linear(x.transpose(0, 1), cell.weight_ih, cell.bias_ih).contiguous()
        traced = tracing()  # then no shortcut may branch on values: masks always apply
        if is_init is not None:
            if traced or bool(is_init[:, 0].any()):
                h0 = torch.where(is_init[:, 0], 0.0 if h_reset is None else h_reset[:, 0], h0)
            # resets after the first step cost work in every step: skip them when absent
            is_init = is_init[:, 1:] if traced or bool(is_init[:, 1:].any()) else None
        keep = add = None
        if is_init is not None:
            keep = torch.cat([torch.ones_like(is_init[:, :1]), ~is_init], 1)
            keep = keep.transpose(0, 1).to(x.dtype).contiguous()
            if h_reset is not None:  # hp_t = keep_t h_{t-1} + (1 - keep_t) h_reset_t
                add = (h_reset.transpose(0, 1) * (1 - keep)).contiguous()
        if valid is not None and not traced and bool(valid.all()):
            valid = None
        valid_tm = None if valid is None else valid.transpose(0, 1).contiguous()
        steps = self.solver.fused_scan_steps(self.steps)  # Euler sub-steps the scan runs
        if isinstance(dt, Tensor):
            hs = step_size(dt.transpose(0, 1), steps).to(x.dtype).contiguous()
        else:
            hs = step_size(dt, steps)
        out = gruode_euler_scan(
            xw, h0.contiguous(), keep, valid_tm, hs, steps,
            cell, self.ode_func.lin1, self.ode_func.lin2, add=add,
        )  # fmt: skip
        return out.transpose(0, 1)

    def _loop_sequence(self, x, dt, h0, is_init, valid, h_reset=None) -> Tensor:
        h = h0
        outs = []
        for t in range(x.shape[1]):
            reset = 0.0 if h_reset is None else h_reset[:, t]
            hp = h if is_init is None else torch.where(is_init[:, t], reset, h)
            dt_t = dt[:, t] if isinstance(dt, Tensor) else dt
            h_new = self(x[:, t], hp, dt_t, check=False)
            if valid is not None:
                h_new = torch.where(valid[:, t], h_new, h)
            outs.append(h_new)
            h = h_new
        return torch.stack(outs, 1)


class GRUODEModule(TensorDictModuleBase):
    """TensorDict wrapper of :class:`GRUODECell`, a drop-in for TorchRL's ``GRUModule``.

    The constructor is ``GRUModule``'s, extended with the ODE's settings; reads
    ``in_keys = [input, state, "is_init"]`` (plus ``dt_key`` when given) and writes
    ``out_keys = [output, ("next", state)]``. The output is the last layer's state
    after the ODE solve, ``h_t``; ``("next", state)`` carries every layer's state to
    the next step (``step_mdp`` moves it to the root). The state is
    ``[..., num_layers, hidden_size]``, as ``GRUModule``'s (``flat_state=True``:
    ``[..., hidden_size]``, one layer).

    * **Sequential mode** (default; collection): one step per call, any batch
      shape; the state is reset to zero where ``is_init``. A missing state is
      zero, as in ``GRUModule``; when it is missing on a step that is not a reset
      a one-time warning names the fix (append :meth:`make_tensordict_primer` to
      the env), since the state is then lost between steps.
    * **Recurrent mode** (``with torchrl.modules.set_recurrent_mode(True)``, or
      ``default_recurrent_mode=True``; training): the last batch dim is time. The
      state before the first step is, by ``initial_state``:

      - ``"stored"`` (default, as ``GRUModule``): the stored ``state`` of the first
        step (zeros if the key is absent, with the warning above unless every
        first step is a reset); the first step's ``is_init`` does not reset it
        (the stored state is the state there even where a sampler marks a slice
        start ``is_init``; at a true episode start it is the primer's zero). So
        unshifted and shifted GAE agree and ``BurnInTransform`` works.
      - ``"zero"``: zero, the paper's setting (the agents and recipes pass it).

      Without an ``is_init`` key each row is one sequence from its first step (as
      when a loss selects only some keys). Inside the sequence, at every
      ``is_init`` the state restarts from the stored state of that step (zero
      where a primer wrote it at an episode start; ``GRUModule`` does the same),
      or from zero with ``initial_state="zero"``. Every step's state is written
      to ``("next", state)``.
    * **Padding**: where ``mask_key`` (``("collector", "mask")`` by default, as the
      ``SliceSampler`` pads short episodes) is present and False, the step leaves
      the state unchanged, in both modes.

    Args:
        input_size: features of the input key.
        hidden_size: features of the state.
        num_layers: stacked GRU-ODE layers; layer ``l + 1`` reads layer ``l``'s
            output at the same step, and each integrates its own state over the
            interval.
        bias: whether the GRU cells have biases.
        batch_first: must be True (time is the last batch dim), as ``GRUModule``.
        dropout: dropout on each layer's output but the last, in training mode
            (as ``nn.GRU``).
        bidirectional: not supported (``NotImplementedError``): a policy acts
            causally and cannot read future observations.
        python_based: run the reference autograd loop instead of the fused scan
            (``GRUModule``'s flag for its Python GRU).

    Keyword Args:
        in_key, in_keys, out_key, out_keys: exclusive pairs as in ``GRUModule``;
            ``in_key="x"`` means ``in_keys=["x", "recurrent_state"]`` and
            ``out_key="h"`` means ``out_keys=["h", ("next", "recurrent_state")]``.
        device: where the parameters live.
        default_recurrent_mode: the mode used outside any ``set_recurrent_mode``.
        dt: the constant interval used when ``dt_key`` is None (default
            :data:`~torchrl_gruode.ode.DEFAULT_DT`, the paper's on every regular
            task). Checked when built, saved in the state dict and checked on load.
        dt_key: key of the per-step interval (shape ``[*batch, 1]``), e.g. ``"dt"``.
        method, steps, ode_hidden_size: passed to :class:`GRUODECell` (3 Euler
            steps of ``dt / 3`` by default, as the code the paper runs).
        initial_state: ``"stored"`` or ``"zero"``, see above.
        mask_key: key of the padding mask, or None to ignore padding.
        flat_state: store the state as ``[..., hidden_size]`` (needs
            ``num_layers=1``; the layout of this project's agents).

    With ``dt=0`` the ODE does nothing and the module equals ``GRUModule`` holding
    the same GRU weights (``tests/modules/test_gruode_contract.py``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.modules import set_recurrent_mode
        >>> gruode = GRUODEModule(3, 8, in_key="x", out_key="h", dt_key="dt")
        >>> data = TensorDict({
        ...     "x": torch.randn(2, 5, 3),
        ...     "dt": torch.full((2, 5, 1), 0.05),
        ...     "is_init": torch.zeros(2, 5, 1, dtype=torch.bool),
        ... }, batch_size=[2, 5])
        >>> data["is_init"][:, 0] = True
        >>> with set_recurrent_mode(True):
        ...     out = gruode(data)
        >>> out["h"].shape, out["next", "recurrent_state"].shape
        (torch.Size([2, 5, 8]), torch.Size([2, 5, 1, 8]))
        >>> step = data[:, 0].set("recurrent_state", torch.zeros(2, 1, 8))
        >>> gruode(step)["h"].shape  # sequential mode: one step
        torch.Size([2, 8])
        >>> h, h_next = gruode(x=torch.randn(2, 3), dt=torch.full((2, 1), 0.1),
        ...                    is_init=torch.ones(2, 1, dtype=torch.bool))  # keyword call
        >>> h_next.shape
        torch.Size([2, 1, 8])
    """

    DEFAULT_IN_KEYS = [keys.RECURRENT_STATE]
    DEFAULT_OUT_KEYS = [("next", keys.RECURRENT_STATE)]

    def __init__(
        self,
        input_size: int,
        hidden_size: int,
        num_layers: int = 1,
        bias: bool = True,
        batch_first: bool = True,
        dropout: float = 0.0,
        bidirectional: bool = False,
        python_based: bool = False,
        *,
        in_key: NestedKey | None = None,
        in_keys: list[NestedKey] | None = None,
        out_key: NestedKey | None = None,
        out_keys: list[NestedKey] | None = None,
        device: torch.device | str | None = None,
        default_recurrent_mode: bool | None = None,
        dt: float = DEFAULT_DT,
        dt_key: NestedKey | None = None,
        method: str = "euler",
        steps: int = 3,
        ode_hidden_size: int | None = None,
        initial_state: Literal["stored", "zero"] = "stored",
        mask_key: NestedKey | None = keys.MASK,
        flat_state: bool = False,
    ):
        super().__init__()
        _check_sizes(
            input_size=input_size, hidden_size=hidden_size, ode_hidden_size=ode_hidden_size
        )
        if bidirectional:
            raise NotImplementedError(
                "GRUODEModule(bidirectional=True) is not supported: a recurrent policy acts "
                "step by step and cannot read future observations (and the ODE flows forward "
                "in time)."
            )
        if not batch_first:
            raise ValueError(
                "GRUODEModule needs batch_first=True (time is the last batch dim of the "
                "tensordict), as GRUModule"
            )
        if isinstance(num_layers, bool) or not isinstance(num_layers, int) or num_layers < 1:
            raise ValueError(f"num_layers must be an integer >= 1, got num_layers={num_layers!r}")
        if not 0.0 <= float(dropout) <= 1.0:
            raise ValueError(f"dropout must be in [0, 1], got dropout={dropout!r}")
        if flat_state and num_layers != 1:
            raise ValueError(
                f"flat_state=True stores one layer's state; got num_layers={num_layers}"
            )
        for name, value in (("in_keys", in_keys), ("out_keys", out_keys)):
            if isinstance(value, str):
                raise TypeError(
                    f"{name} must be a list of keys, got the str {value!r}; pass "
                    f"{name[:-1]}={value!r} or {name}=[{value!r}, ...]"
                )
        if not ((in_key is None) ^ (in_keys is None)):
            raise ValueError(
                "Either in_keys or in_key must be specified but not both or none. "
                f"Got in_keys={in_keys} and in_key={in_key}."
            )
        if not ((out_key is None) ^ (out_keys is None)):
            raise ValueError(
                "Either out_keys or out_key must be specified but not both or none. "
                f"Got out_keys={out_keys} and out_key={out_key}."
            )
        if in_key is not None:
            in_keys = [in_key, *self.DEFAULT_IN_KEYS]
        if out_key is not None:
            out_keys = [out_key, *self.DEFAULT_OUT_KEYS]
        in_keys = unravel_key_list(list(in_keys))
        out_keys = unravel_key_list(list(out_keys))
        in_keys = [k for k in in_keys if k != keys.IS_INIT]
        if dt_key is not None:
            dt_key = unravel_key(dt_key)
            in_keys = [k for k in in_keys if k != dt_key]
        if len(in_keys) != 2:
            raise ValueError(
                "GRUODEModule expects in_keys = [input, state] (optionally followed by "
                f"'is_init'), got in_keys={in_keys}"
            )
        if len(out_keys) != 2:
            raise ValueError(
                f"GRUODEModule expects out_keys = [output, ('next', state)], got out_keys={out_keys}"
            )
        state_out = out_keys[1] if isinstance(out_keys[1], tuple) else (out_keys[1],)
        state_in = in_keys[1] if isinstance(in_keys[1], tuple) else (in_keys[1],)
        if state_out != ("next", *state_in):
            raise ValueError(
                "GRUODEModule's state output must be ('next', <state in_key>) so that step_mdp "
                f"carries it; got in_keys={in_keys} and out_keys={out_keys}"
            )
        if initial_state not in ("zero", "stored"):
            raise ValueError(
                f"initial_state must be 'zero' or 'stored', got initial_state={initial_state!r}"
            )
        check_dt(dt)  # the constant interval, checked once here
        cell_kwargs = dict(
            method=method, steps=steps, ode_hidden_size=ode_hidden_size, bias=bias,
            fused=not python_based, device=device,
        )  # fmt: skip
        self.cell = GRUODECell(input_size, hidden_size, **cell_kwargs)
        self.upper_cells = nn.ModuleList(
            GRUODECell(hidden_size, hidden_size, **cell_kwargs) for _ in range(num_layers - 1)
        )
        self.dropout = nn.Dropout(float(dropout)) if dropout and num_layers > 1 else None
        self.num_layers = num_layers
        self.flat_state = flat_state
        self.dt = float(dt)
        self.dt_key = dt_key
        self.initial_state = initial_state
        self.mask_key = None if mask_key is None else unravel_key(mask_key)
        self.in_keys = in_keys + [keys.IS_INIT] + ([dt_key] if dt_key is not None else [])
        self.out_keys = out_keys
        self._recurrent_mode = default_recurrent_mode
        self._warned_missing_state = False
        self._register_load_state_dict_pre_hook(_fill_missing_extra_state, with_module=True)

    def get_extra_state(self) -> dict:
        """The settings saved with the weights beyond the cells': ``{"dt", "num_layers"}``."""
        return {"dt": self.dt, "num_layers": self.num_layers}

    def set_extra_state(self, state: dict) -> None:
        """Check that loaded weights belong to a module with this ``dt``.

        Examples:
            >>> a = GRUODEModule(2, 4, in_key="x", out_key="h", dt=0.1)
            >>> GRUODEModule(2, 4, in_key="x", out_key="h", dt=0.05).load_state_dict(a.state_dict())
            Traceback (most recent call last):
            ...
            ValueError: the state dict was saved by a GRUODEModule with dt=0.1; this one has dt=0.05: build it with the same dt
        """
        dt = state.get("dt", self.dt)
        if dt != self.dt:
            raise ValueError(
                f"the state dict was saved by a GRUODEModule with dt={dt}; this one has "
                f"dt={self.dt}: build it with the same dt"
            )

    @property
    def cells(self) -> list[GRUODECell]:
        """The layers' cells, bottom first (``cells[0] is cell``)."""
        return [self.cell, *self.upper_cells]

    @property
    def python_based(self) -> bool:
        """Whether the cells run the reference autograd loop instead of the fused scan."""
        return not self.cell.fused

    @property
    def input_key(self) -> NestedKey:
        """Key of the encoder input ``x_t`` (``in_keys[0]``)."""
        return self.in_keys[0]

    @property
    def state_key(self) -> NestedKey:
        """Key of the recurrent state read at the root and written under ``"next"``."""
        return self.in_keys[1]

    @property
    def hidden_size(self) -> int:
        """Size ``H`` of the hidden state."""
        return self.cell.hidden_size

    @property
    def state_shape(self) -> tuple[int, ...]:
        """Shape of one sample's state: ``(num_layers, H)``, or ``(H,)`` with ``flat_state``."""
        if self.flat_state:
            return (self.hidden_size,)
        return (self.num_layers, self.hidden_size)

    @property
    def recurrent_mode(self) -> bool:
        """The mode in effect: the enclosing ``set_recurrent_mode``, else ``default_recurrent_mode``."""
        mode = _global_recurrent_mode()
        if mode is None:
            return bool(self._recurrent_mode)
        return mode

    def make_tensordict_primer(self):
        """A ``TensorDictPrimer`` that gives the env a zero state of shape :attr:`state_shape`.

        Examples:
            >>> from torchrl.envs import GymEnv, InitTracker, TransformedEnv
            >>> module = GRUODEModule(3, 8, num_layers=2, in_key="observation", out_key="h")
            >>> env = TransformedEnv(GymEnv("Pendulum-v1"), InitTracker())
            >>> env.append_transform(module.make_tensordict_primer())  # doctest: +ELLIPSIS
            TransformedEnv(...)
            >>> env.reset()["recurrent_state"].shape
            torch.Size([2, 8])
        """
        from torchrl.envs import TensorDictPrimer

        return TensorDictPrimer(
            {self.state_key: Unbounded(shape=self.state_shape)}, expand_specs=True
        )

    def _get(self, td: TensorDictBase, key: NestedKey, fix: str) -> Tensor:
        value = td.get(key, None)
        if value is None:
            raise MissingKeyError(
                f"GRUODEModule needs the key {key!r}, which the input tensordict lacks "
                f"(it has {sorted(map(str, td.keys(True, True)))}). {fix}"
            )
        return value

    def interval(
        self, tensordict: TensorDictBase, batch: torch.Size | None = None
    ) -> float | Tensor:
        """The interval of a call, validated once here (the module's entry): the constant
        ``dt`` (checked when built), or the ``dt_key`` entry of shape ``[*batch, 1]``
        (``batch``: the tensordict's by default), finite and >= 0.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> module = GRUODEModule(2, 4, in_key="x", out_key="h", dt_key="dt")
            >>> module.interval(TensorDict({"dt": torch.full((3, 1), 0.2)}, [3])).shape
            torch.Size([3, 1])
            >>> module.interval(TensorDict({"dt": torch.full((3, 1), -0.2)}, [3]))
            Traceback (most recent call last):
            ...
            ValueError: dt must be finite and >= 0 everywhere, got offending values [-0.20000000298023224, -0.20000000298023224, -0.20000000298023224] (of a tensor of shape (3, 1))
        """
        if self.dt_key is None:
            return self.dt
        dt = self._get(
            tensordict,
            self.dt_key,
            "Add the interval to the env (torchrl_gruode.envs.make_env does), or build the "
            "module with dt_key=None to use the constant dt.",
        )
        batch = tensordict.shape if batch is None else batch
        if tuple(dt.shape) != (*batch, 1):
            raise ValueError(
                f"GRUODEModule expected the interval {self.dt_key!r} of shape {[*batch, 1]} "
                f"(the batch shape plus a trailing 1), got shape {list(dt.shape)}"
            )
        return check_dt(dt)

    def _missing_state(self, starts: Tensor) -> None:
        """Warn once when the state is absent on a step that is not a reset."""
        if self._warned_missing_state or tracing() or bool(starts.all()):
            return
        self._warned_missing_state = True
        warnings.warn(
            f"GRUODEModule: the state {self.state_key!r} is missing on a step that is not a "
            "reset (is_init is False), so zeros are used and the memory of the previous "
            "steps is lost. Append module.make_tensordict_primer() to the env (or "
            "torchrl.modules.utils.get_primers_from_module(policy)) so that the state is "
            "carried between steps.",
            stacklevel=3,
        )

    def _check_state(self, h: Tensor, batch: torch.Size) -> None:
        if h.shape != (*batch, *self.state_shape):
            raise ValueError(
                f"GRUODEModule expected the state {self.state_key!r} of shape "
                f"{[*batch, *self.state_shape]} (batch shape plus {list(self.state_shape)}), "
                f"got shape {list(h.shape)}"
            )

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        x = self._get(tensordict, self.input_key, "")
        valid = None if self.mask_key is None else tensordict.get(self.mask_key, None)
        if self.recurrent_mode:
            if tensordict.ndim == 0:
                raise ValueError(
                    "GRUODEModule in recurrent mode needs a tensordict with a time dimension "
                    "(the last batch dim); got batch_size=[]"
                )
            is_init = tensordict.get(keys.IS_INIT, None)
            if is_init is None:  # each row is one sequence (e.g. a loss's own selection)
                shape = (*tensordict.shape, 1)
                is_init = torch.zeros(shape, dtype=torch.bool, device=x.device)
                is_init = torch.cat([torch.ones_like(is_init[..., :1, :]), is_init[..., 1:, :]], -2)
            return self._forward_sequence(tensordict, x, is_init.bool(), valid)
        is_init = self._get(
            tensordict, keys.IS_INIT, "Append torchrl.envs.InitTracker() to the env."
        ).bool()
        cell = self._modules["cell"]  # see ODEFunc.field
        _check_last_dim("x", x, cell.input_size)
        batch = x.shape[:-1]
        dt = self.interval(tensordict, batch)
        h = tensordict.get(self.state_key, None)
        if h is None:
            self._missing_state(is_init)
            h = x.new_zeros(*batch, *self.state_shape)
        else:
            self._check_state(h, batch)
        # batch 1: one thread (see _threads.py); a compiled graph cannot switch threads
        threads = nullcontext() if tracing() else single_thread(batch.numel() == 1)
        with threads:
            h_prev = h
            if self.num_layers == 1:  # the common case, without stacking
                h0 = h if self.flat_state else h.squeeze(-2)
                y = cell._step(x, torch.where(is_init, 0.0, h0), dt)
                h = y if self.flat_state else y.unsqueeze(-2)
            else:
                layers = torch.where(is_init.unsqueeze(-1), 0.0, h)  # [..., 1, 1] on [..., L, H]
                inp, new = x, []
                for i, cell in enumerate(self.cells):
                    y = cell._step(inp, layers[..., i, :], dt)
                    new.append(y)
                    last = i == self.num_layers - 1
                    inp = y if self.dropout is None or last else self.dropout(y)
                h = torch.stack(new, -2)
            if valid is not None:  # a padded step carries the state unchanged
                h = torch.where(valid.reshape(*batch, *([1] * len(self.state_shape))), h, h_prev)
                y = h if self.flat_state else h[..., -1, :]  # the output: the last layer's state
        tensordict.set(self.out_keys[0], y)
        tensordict.set(self.out_keys[1], h)
        return tensordict

    def _forward_sequence(self, tensordict, x, is_init, valid):
        shape = tensordict.shape
        if len(shape) == 0:
            raise ValueError(
                "GRUODEModule in recurrent mode needs a tensordict with a time dimension "
                "(the last batch dim); got batch_size=[]"
            )
        dt = self.interval(tensordict)
        T = shape[-1]
        B = shape[:-1].numel()
        H, L = self.hidden_size, self.num_layers
        x = x.reshape(B, T, x.shape[-1])
        is_init = is_init.reshape(B, T, 1)
        h0 = h_reset = [None] * L
        if self.initial_state == "stored":
            stored = tensordict.get(self.state_key, None)
            if stored is None:
                self._missing_state(is_init[:, 0])
            else:
                self._check_state(stored, shape)
                stored = stored.reshape(B, T, L, H)
                h0 = list(stored[:, 0].unbind(1))
                h_reset = list(stored.unbind(2))  # each reset starts from the stored state
            # the stored state is the state at the start: the first step does not reset it
            is_init = torch.cat([torch.zeros_like(is_init[:, :1]), is_init[:, 1:]], 1)
        if isinstance(dt, Tensor):
            dt = dt.reshape(B, T, 1)
        if valid is not None:
            valid = valid.reshape(B, T, 1)
        inp, states = x, []
        for i, cell in enumerate(self.cells):
            hs = cell.forward_sequence(
                inp, dt, h0=h0[i], is_init=is_init, valid=valid, check=False, h_reset=h_reset[i]
            )
            states.append(hs)
            inp = hs if self.dropout is None or i == L - 1 else self.dropout(hs)
        out = states[-1].reshape(*shape, H)
        if self.flat_state:
            nxt = out
        else:
            nxt = (states[0].unsqueeze(-2) if L == 1 else torch.stack(states, -2)).reshape(*shape, L, H)
        tensordict.set(self.out_keys[0], out)
        tensordict.set(self.out_keys[1], nxt)
        return tensordict
