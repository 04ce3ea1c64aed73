"""The GRU-ODE recurrent core: a GRU cell step, then an ODE solve over the interval.

``h~_t = GRUCell(x_t, h_{t-1})``, ``h_t = ODESolve(f_theta, h~_t, dt_t)`` (paper
Eq. 3 and Algorithm 1). :class:`GRUODECell` is the math on plain tensors;
:class:`GRUODEModule` is its TensorDict wrapper, a drop-in where TorchRL's
:class:`~torchrl.modules.GRUModule` goes (primer, ``is_init`` resets,
``set_recurrent_mode``).
"""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDictBase, unravel_key, unravel_key_list
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.data import Unbounded
from torchrl.modules import recurrent_mode as _global_recurrent_mode

from torchrl_gruode.modules._gruode_scan import gruode_euler_scan
from torchrl_gruode.modules._threads import single_thread
from torchrl_gruode.ode import check_dt, check_steps, get_solver, odesolve

__all__ = ["ODEFunc", "GRUODECell", "GRUODEModule", "MissingKeyError"]


class MissingKeyError(KeyError):
    """A key a module needs is absent; the message says how to provide it.

    Examples:
        >>> str(MissingKeyError("add the primer"))
        'add the primer'
    """

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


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
        inner = hidden_size if ode_hidden_size is None else ode_hidden_size
        self.lin1 = nn.Linear(hidden_size, inner)
        self.lin2 = nn.Linear(inner, hidden_size)

    def forward(self, h: Tensor) -> Tensor:
        return self.lin2(torch.tanh(self.lin1(h)))


def _check_last_dim(name: str, tensor: Tensor, expected: int) -> None:
    if tensor.shape[-1] != expected:
        raise ValueError(
            f"GRUODECell expected {name} with last dimension {expected}, "
            f"got shape {tuple(tensor.shape)} (last dimension {tensor.shape[-1]})"
        )


class GRUODECell(nn.Module):
    """One GRU-ODE step on tensors: ``h_next = ODESolve(f, GRUCell(x, h), dt)``.

    Args:
        input_size: features of ``x``.
        hidden_size: features of ``h``.

    Keyword Args:
        method: solver name, a key of :data:`torchrl_gruode.ode.SOLVERS`.
        steps: solver sub-steps per interval.
        ode_hidden_size: inner width of the default :class:`ODEFunc`.

    Attributes:
        gru_cell (nn.GRUCell): the discrete update.
        ode_func (nn.Module): the vector field ``h -> dh/dt``; replace it with any
            module of the same signature.

    :meth:`forward` takes any leading batch dims; :meth:`forward_sequence` runs a
    whole ``[B, T]`` sequence with resets and padding. With the default
    ``ODEFunc`` and ``method="euler"`` the sequence runs through a fused scan
    with a hand-written backward (see ``_gruode_scan.py``); otherwise it loops
    over :meth:`forward` under autograd (the reference path, ``fused=False``).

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
        steps: int = 1,
        ode_hidden_size: int | None = None,
    ):
        super().__init__()
        get_solver(method)
        check_steps(steps)
        self.input_size = input_size
        self.hidden_size = hidden_size
        self.method = method
        self.steps = steps
        self.gru_cell = nn.GRUCell(input_size, hidden_size)
        self.ode_func = ODEFunc(hidden_size, ode_hidden_size)
        self.fused = True

    def extra_repr(self) -> str:
        return f"method={self.method!r}, steps={self.steps}"

    def forward(self, x: Tensor, h: Tensor, dt: float | Tensor) -> Tensor:
        _check_last_dim("x", x, self.input_size)
        _check_last_dim("h", h, self.hidden_size)
        batch = h.shape[:-1]
        flat = x.dim() > 2 or h.dim() > 2
        if flat:
            x = x.expand(*batch, self.input_size).reshape(-1, self.input_size)
        h2 = h.reshape(-1, self.hidden_size) if flat else h
        if self.uses_fused_scan and h2.dim() == 2:
            # The default cell as direct functional calls: the same math as the modules
            # (the fused=False path) without their per-call overhead, about half of a
            # batch-1 step.
            cell, f = self.gru_cell, self.ode_func
            h_tilde = torch.gru_cell(x, h2, cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh)

            def func(y: Tensor) -> Tensor:
                u = torch.tanh(nn.functional.linear(y, f.lin1.weight, f.lin1.bias))
                return nn.functional.linear(u, f.lin2.weight, f.lin2.bias)
        else:
            h_tilde, func = self.gru_cell(x, h2), self.ode_func
        h_tilde = h_tilde.reshape(h.shape) if flat else h_tilde
        return odesolve(func, h_tilde, dt, method=self.method, steps=self.steps)

    @property
    def uses_fused_scan(self) -> bool:
        """Whether :meth:`forward_sequence` takes the fused Euler scan (and :meth:`forward`
        the matching direct functional calls); ``fused=False`` gives the module path."""
        return self.fused and self.method == "euler" and type(self.ode_func) is ODEFunc

    def forward_sequence(
        self,
        x: Tensor,
        dt: float | Tensor,
        *,
        h0: Tensor | None = None,
        is_init: Tensor | None = None,
        valid: Tensor | None = None,
        check: bool = True,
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
            check: validate ``dt`` (finite, >= 0).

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
        if self.uses_fused_scan and not dt_requires_grad:
            return self._fused_sequence(x, dt, h0, is_init, valid)
        return self._loop_sequence(x, dt, h0, is_init, valid)

    def _fused_sequence(self, x, dt, h0, is_init, valid) -> Tensor:
        cell = self.gru_cell
        xw = nn.functional.linear(x.transpose(0, 1), cell.weight_ih, cell.bias_ih).contiguous()
        if is_init is not None:
            if bool(is_init[:, 0].any()):
                h0 = torch.where(is_init[:, 0], 0.0, h0)
            # resets after the first step cost work in every step: skip them when absent
            is_init = is_init[:, 1:] if bool(is_init[:, 1:].any()) else None
        keep = None
        if is_init is not None:
            keep = torch.cat([torch.ones_like(is_init[:, :1]), ~is_init], 1)
            keep = keep.transpose(0, 1).to(x.dtype).contiguous()
        if valid is not None and bool(valid.all()):
            valid = None
        valid_tm = None if valid is None else valid.transpose(0, 1).contiguous()
        if isinstance(dt, Tensor):
            hs = (dt.transpose(0, 1) / self.steps).to(x.dtype).contiguous()
        else:
            hs = dt / self.steps
        out = gruode_euler_scan(
            xw, h0.contiguous(), keep, valid_tm, hs, self.steps,
            cell, self.ode_func.lin1, self.ode_func.lin2,
        )  # fmt: skip
        return out.transpose(0, 1)

    def _loop_sequence(self, x, dt, h0, is_init, valid) -> Tensor:
        h = h0
        outs = []
        for t in range(x.shape[1]):
            hp = h if is_init is None else torch.where(is_init[:, t], 0.0, h)
            dt_t = dt[:, t] if isinstance(dt, Tensor) else dt
            h_new = self(x[:, t], hp, dt_t)
            if valid is not None:
                h_new = torch.where(valid[:, t], h_new, h)
            outs.append(h_new)
            h = h_new
        return torch.stack(outs, 1)


class GRUODEModule(TensorDictModuleBase):
    """TensorDict wrapper of :class:`GRUODECell`, in the style of TorchRL's ``GRUModule``.

    Reads ``in_keys = [input, state, "is_init"]`` (plus ``dt_key`` when given) and
    writes ``out_keys = [output, ("next", state)]``. The output is the state after
    the ODE solve, ``h_t``; ``("next", state)`` carries it to the next step
    (``step_mdp`` moves it to the root).

    * **Sequential mode** (default; collection): one step per call, any batch
      shape; the state is reset to zero where ``is_init``. The state key must be
      present: add :meth:`make_tensordict_primer` to the env.
    * **Recurrent mode** (``with torchrl.modules.set_recurrent_mode(True)``, or
      ``default_recurrent_mode=True``; training): the last batch dim is time. The
      state before the first step is zero (``initial_state="zero"``, the paper's
      setting) or the stored ``state`` of the first step
      (``initial_state="stored"``); inside the sequence it is reset at every
      ``is_init``. Every step's state is written to ``("next", state)``.
    * **Padding**: where ``mask_key`` (``("collector", "mask")`` by default, as the
      ``SliceSampler`` pads short episodes) is present and False, the step leaves
      the state unchanged, in both modes.

    Args:
        input_size: features of the input key.
        hidden_size: features of the state.

    Keyword Args:
        method, steps, ode_hidden_size: passed to :class:`GRUODECell`.
        dt: the constant interval used when ``dt_key`` is None (the paper uses
            0.1 on every regular task).
        dt_key: key of the per-step interval (shape ``[..., 1]``), e.g. ``"dt"``.
        in_key, in_keys, out_key, out_keys: exclusive pairs as in ``GRUModule``;
            ``in_key="x"`` means ``in_keys=["x", "recurrent_state"]`` and
            ``out_key="h"`` means ``out_keys=["h", ("next", "recurrent_state")]``.
        default_recurrent_mode: the mode used outside any ``set_recurrent_mode``.
        initial_state: ``"zero"`` or ``"stored"``, see above.
        mask_key: key of the padding mask, or None to ignore padding.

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
        >>> with set_recurrent_mode(True):
        ...     out = gruode(data)
        >>> out["h"].shape, out["next", "recurrent_state"].shape
        (torch.Size([2, 5, 8]), torch.Size([2, 5, 8]))
        >>> step = data[:, 0].set("recurrent_state", torch.zeros(2, 8))
        >>> gruode(step)["h"].shape  # sequential mode: one step
        torch.Size([2, 8])
    """

    DEFAULT_IN_KEYS = ["recurrent_state"]
    DEFAULT_OUT_KEYS = [("next", "recurrent_state")]

    def __init__(
        self,
        input_size: int,
        hidden_size: int,
        *,
        method: str = "euler",
        steps: int = 1,
        dt: float = 0.1,
        dt_key: NestedKey | None = None,
        in_key: NestedKey | None = None,
        in_keys: list[NestedKey] | None = None,
        out_key: NestedKey | None = None,
        out_keys: list[NestedKey] | None = None,
        default_recurrent_mode: bool | None = None,
        initial_state: Literal["zero", "stored"] = "zero",
        ode_hidden_size: int | None = None,
        mask_key: NestedKey | None = ("collector", "mask"),
    ):
        super().__init__()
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
        in_keys = [k for k in in_keys if k != "is_init"]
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
        check_dt(dt)
        self.cell = GRUODECell(
            input_size, hidden_size, method=method, steps=steps, ode_hidden_size=ode_hidden_size
        )
        self.dt = float(dt)
        self.dt_key = dt_key
        self.initial_state = initial_state
        self.mask_key = None if mask_key is None else unravel_key(mask_key)
        self.in_keys = in_keys + ["is_init"] + ([dt_key] if dt_key is not None else [])
        self.out_keys = out_keys
        self._recurrent_mode = default_recurrent_mode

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
    def recurrent_mode(self) -> bool:
        """The mode in effect: the enclosing ``set_recurrent_mode``, else ``default_recurrent_mode``."""
        mode = _global_recurrent_mode()
        if mode is None:
            return bool(self._recurrent_mode)
        return mode

    def make_tensordict_primer(self):
        """A ``TensorDictPrimer`` that gives the env a zero state of shape ``[hidden_size]``.

        Examples:
            >>> from torchrl.envs import GymEnv, InitTracker, TransformedEnv
            >>> module = GRUODEModule(3, 8, in_key="observation", out_key="h")
            >>> env = TransformedEnv(GymEnv("Pendulum-v1"), InitTracker())
            >>> env.append_transform(module.make_tensordict_primer())  # doctest: +ELLIPSIS
            TransformedEnv(...)
            >>> env.reset()["recurrent_state"].shape
            torch.Size([8])
        """
        from torchrl.envs import TensorDictPrimer

        return TensorDictPrimer(
            {self.state_key: Unbounded(shape=(self.hidden_size,))}, expand_specs=True
        )

    def _get(self, td: TensorDictBase, key: NestedKey, fix: str) -> Tensor:
        value = td.get(key, None)
        if value is None:
            raise MissingKeyError(
                f"GRUODEModule needs the key {key!r}, which the input tensordict lacks "
                f"(it has {sorted(map(str, td.keys(True, True)))}). {fix}"
            )
        return value

    def _dt(self, td: TensorDictBase) -> float | Tensor:
        if self.dt_key is None:
            return self.dt
        return self._get(
            td,
            self.dt_key,
            "Add the interval to the env (torchrl_gruode.envs.make_env does), or build the "
            "module with dt_key=None to use the constant dt.",
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        is_init = self._get(
            tensordict, "is_init", "Append torchrl.envs.InitTracker() to the env."
        ).bool()
        x = self._get(tensordict, self.input_key, "")
        dt = self._dt(tensordict)
        valid = None if self.mask_key is None else tensordict.get(self.mask_key, None)
        if self.recurrent_mode:
            return self._forward_sequence(tensordict, x, is_init, dt, valid)
        h = self._get(
            tensordict,
            self.state_key,
            "In sequential mode the previous state must be in the tensordict: append "
            "module.make_tensordict_primer() to the env (or use set_recurrent_mode(True) "
            "for whole sequences).",
        )
        with single_thread(h.numel() <= self.hidden_size):  # batch 1: see _threads.py
            h_prev = h
            h = torch.where(is_init, 0.0, h)
            h = self.cell(x, h, dt)
            if valid is not None:
                h = torch.where(valid.unsqueeze(-1), h, h_prev)
        tensordict.set(self.out_keys[0], h)
        tensordict.set(self.out_keys[1], h)
        return tensordict

    def _forward_sequence(self, tensordict, x, is_init, dt, valid):
        shape = tensordict.shape
        if len(shape) == 0:
            raise ValueError(
                "GRUODEModule in recurrent mode needs a tensordict with a time dimension "
                "(the last batch dim); got batch_size=[]"
            )
        T = shape[-1]
        B = shape[:-1].numel()
        H = self.hidden_size
        x = x.reshape(B, T, x.shape[-1])
        is_init = is_init.reshape(B, T, 1)
        h0 = None
        if self.initial_state == "stored":
            h_stored = self._get(
                tensordict,
                self.state_key,
                "initial_state='stored' needs the state saved at collection time (the "
                "primer writes it); use initial_state='zero' otherwise.",
            )
            h0 = h_stored.reshape(B, T, H)[:, 0]
            # the stored state is the state at the start: do not reset it at step 0
            is_init = is_init.clone()
            is_init[:, 0] = False
        if isinstance(dt, Tensor):
            dt = dt.reshape(B, T, 1)
        if valid is not None:
            valid = valid.reshape(B, T, 1)
        hs = self.cell.forward_sequence(x, dt, h0=h0, is_init=is_init, valid=valid)
        hs = hs.reshape(*shape, H)
        tensordict.set(self.out_keys[0], hs)
        tensordict.set(self.out_keys[1], hs)
        return tensordict
