"""The core interface and its registry: what a memory model must provide to an encoder.

A *core* is the memory of a :class:`~torchrl_gruode.modules.encoders.ContextEncoder`:
it maps the embedded inputs ``x_t`` and its state to the features ``h_t`` the context
head reads. Every core is a :class:`Core` (an ``nn.Module``) with the same few
methods, so the encoder never branches on a core's name:

* :meth:`Core.interval`: the step's interval read from a tensordict and validated
  there, once (the entry point); :meth:`Core.step` and :meth:`Core.scan` take it as
  it returns it;
* :attr:`Core.state_names` (the state keys are ``"<prefix>_<name>"``) and, for a
  recurrent core, ``make_tensordict_primer()`` (the env transform that gives the
  state; a memoryless core has no such method, as TorchRL's primer search expects);
* ``forward(tensordict)``: the TensorDict path (sequential mode during collection,
  recurrent mode on whole sequences, as TorchRL's RNN modules);
* :meth:`Core.step`: one step on tensors, resetting where ``is_init``;
* :meth:`Core.scan`: a whole ``[B, T]`` window with resets, padding and ``dt``;
* optionally :meth:`Core.acting_weights` and :meth:`Core.acting_step`, the batch-1
  collection fast path of :class:`~torchrl_gruode.modules.acting.ActingPolicy`.

A core class is made available by name with :func:`register_core`, from any
package, so ``make_agent(..., encoder="<name>")`` and ``encoder.core=<name>`` in a
config find it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import ClassVar

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor, nn

from torchrl_gruode import keys
from torchrl_gruode.ode import DEFAULT_DT

__all__ = ["CORES", "Core", "CoreSettings", "get_core", "list_cores", "register_core", "unregister_core"]


@dataclass(frozen=True)
class CoreSettings:
    """What an encoder tells the core it builds: keys, and the interval options.

    Attributes:
        prefix: prefix of the state keys (``"actor"`` gives ``actor_state``).
        input_key: where the embedded inputs ``x_t`` are (TensorDict path).
        output_key: where the core writes its features ``h_t`` (TensorDict path).
        method, steps: the ODE solver of cores that integrate over ``dt``.
        dt: the constant interval when ``dt_key`` is None
            (:data:`~torchrl_gruode.ode.DEFAULT_DT`).
        dt_key: the key of the per-step interval, or None.
        initial_state: ``"zero"`` or ``"stored"``, the state at a sequence start.

    Examples:
        >>> CoreSettings(prefix="critic").state_key("state")
        'critic_state'
    """

    prefix: str = "actor"
    input_key: NestedKey = "actor_x"
    output_key: NestedKey = "actor_h"
    method: str = "euler"
    steps: int = 3
    dt: float = DEFAULT_DT
    dt_key: NestedKey | None = None
    initial_state: str = "zero"

    def state_key(self, name: str) -> str:
        """The key of one state entry: ``"<prefix>_<name>"``.

        Examples:
            >>> CoreSettings(prefix="actor").state_key("state_c")
            'actor_state_c'
        """
        return f"{self.prefix}_{name}"


class Core(nn.Module):
    """Base class of the encoder cores.

    A subclass sets :attr:`state_names` (empty for a memoryless core), implements
    :meth:`build`, :meth:`step` and, for a recurrent core, ``forward`` (the
    TensorDict path) and ``make_tensordict_primer()`` (TorchRL's primer search calls
    it on every submodule that has it, so a memoryless core must not define it). :meth:`scan` defaults to a
    loop of :meth:`step`; the acting fast path defaults to :meth:`step` on torch.

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> class Doubling(Core):  # a memoryless toy core: h = relu(W x), W of size H x E
        ...     @classmethod
        ...     def build(cls, input_size, hidden_size, settings):
        ...         core = cls()
        ...         core.settings, core.linear = settings, nn.Linear(input_size, hidden_size)
        ...         return core
        ...     def step(self, x, state, *, is_init=None, dt=None):
        ...         return torch.relu(self.linear(x)), ()
        >>> core = Doubling.build(4, 8, CoreSettings())
        >>> h, final = core.scan(torch.randn(2, 5, 4), is_init=torch.zeros(2, 5, 1, dtype=torch.bool))
        >>> h.shape, final, core.is_recurrent
        (torch.Size([2, 5, 8]), (), False)
    """

    state_names: ClassVar[tuple[str, ...]] = ()
    """Names of the state entries (``("state",)``; LSTM: ``("state_h", "state_c")``)."""

    settings: CoreSettings

    @classmethod
    def build(cls, input_size: int, hidden_size: int, settings: CoreSettings) -> Core:
        """A core for ``input_size`` embedded inputs and ``hidden_size`` output features."""
        raise NotImplementedError(f"{cls.__name__} must implement the classmethod build")

    # ------------------------------------------------------------------ state
    @property
    def state_keys(self) -> list[str]:
        """The state's keys in a tensordict (empty for a memoryless core)."""
        return [self.settings.state_key(n) for n in self.state_names]

    @property
    def is_recurrent(self) -> bool:
        """Whether the core carries a state across steps."""
        return bool(self.state_names)

    # -------------------------------------------------------- TensorDict path
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Reads ``settings.input_key``, writes ``settings.output_key`` (memoryless cores)."""
        if self.is_recurrent:
            raise NotImplementedError(f"{type(self).__name__} must implement forward(tensordict)")
        x, is_init = tensordict.get(self.settings.input_key), tensordict.get(keys.IS_INIT, None)
        h, _ = self.step(x, (), is_init=is_init, dt=self.interval(tensordict))
        return tensordict.set(self.settings.output_key, h)

    # ----------------------------------------------------------- tensor path
    def interval(self, tensordict: TensorDictBase) -> float | Tensor | None:
        """The interval of a step or window read from ``tensordict`` (None: the core's constant).

        The one place a core validates ``dt``: a core that integrates over it checks it
        here (the ``gruode`` core: shape and values); this default, for cores that
        ignore it, returns the ``settings.dt_key`` entry unchecked.
        """
        key = self.settings.dt_key
        return None if key is None else tensordict.get(key)

    def step(
        self,
        x: Tensor,
        state: tuple[Tensor, ...] | None,
        *,
        is_init: Tensor | None = None,
        dt: float | Tensor | None = None,
    ) -> tuple[Tensor, tuple[Tensor, ...]]:
        """One step: ``(h, next state)`` from ``x`` ``[..., E]`` and the previous state.

        ``state`` holds tensors as the primer stores them (None: zero; ``()`` for a
        memoryless core); the state is reset to zero where ``is_init`` (``[..., 1]``)
        is True. ``dt`` is as :meth:`interval` returns it (validated there, not again).
        """
        raise NotImplementedError(f"{type(self).__name__} must implement step")

    def scan(
        self,
        x: Tensor,
        *,
        is_init: Tensor,
        dt: float | Tensor | None = None,
        h0: tuple[Tensor, ...] | None = None,
        valid: Tensor | None = None,
    ) -> tuple[Tensor, tuple[Tensor, ...]]:
        """A ``[B, T]`` window: ``(h [B, T, H], final state)``.

        The state before the first step is ``h0`` when given (``is_init[:, 0]`` is
        then ignored), else zero; it is reset where ``is_init``; where ``valid``
        (``[B, T]``) is False the state is carried unchanged. ``dt`` is as
        :meth:`interval` returns it for the window. This default loops over :meth:`step`.
        """
        state = tuple(h0) if h0 is not None else None
        outs = []
        for t in range(x.shape[1]):
            reset = is_init[:, t]
            if t == 0 and state is not None:
                reset = torch.zeros_like(reset)  # h0 is the state at the start
            h, new = self.step(x[:, t], state, is_init=reset, dt=_at(dt, t))
            if valid is not None and state is not None:  # padding carries the state
                new = tuple(
                    torch.where(valid[:, t].reshape(-1, *([1] * (s.ndim - 1))), s, p)
                    for s, p in zip(new, state)
                )
            state, _ = new, outs.append(h)
        return torch.stack(outs, 1), tuple(state or ())

    # ------------------------------------------------------ acting fast path
    def acting_weights(self, dry: bool) -> tuple[list[Tensor], dict[str, Tensor] | None]:
        """The batch-1 fast path's cached weights: ``(source parameters, derived tensors)``.

        ``dry=True`` lists only the sources (the cache is rebuilt when one changes).
        The default caches nothing: :meth:`acting_step` then runs :meth:`step`.
        """
        return [], ({} if not dry else None)

    def acting_step(self, xp, x, state: list, weights: dict, dt) -> tuple[object, list]:
        """One collection step on ``xp`` arrays (see :mod:`torchrl_gruode.cores.fast`).

        ``x`` is ``[n, E]``, ``state`` the previous state as ``[n, -1]`` arrays already
        reset where ``is_init``, ``dt`` an ``[n, 1]`` array, a float or None. Returns
        ``(h, next state)`` as arrays. The default runs :meth:`step` through torch.
        """
        from torchrl_gruode.cores.fast import via_torch

        def run(x, *state):
            h, new = self.step(x, tuple(state), dt=dt if not hasattr(dt, "shape") else xp.tensor(dt))
            return (h, *new)

        out = via_torch(xp, run, x, *state)
        out = out if isinstance(out, tuple) else (out,)
        return out[0], list(out[1:])


def _at(dt, t: int):
    return dt[:, t] if isinstance(dt, Tensor) and dt.ndim >= 3 else dt


# ---------------------------------------------------------------- registry
_REGISTRY: dict[str, type[Core]] = {}


def register_core(name: str, *, replace: bool = False) -> Callable[[type[Core]], type[Core]]:
    """Class decorator: make a :class:`Core` subclass available as ``encoder=name``.

    Args:
        name: the core's name (``make_agent(encoder=name)``, ``encoder.core=name``).

    Keyword Args:
        replace: allow replacing a core already registered under ``name``.

    Examples:
        >>> from torchrl_gruode.cores import Core, get_core, register_core, unregister_core
        >>> @register_core("doc_toy")
        ... class Toy(Core):
        ...     pass
        >>> get_core("doc_toy") is Toy
        True
        >>> register_core("doc_toy")(Toy)
        Traceback (most recent call last):
        ...
        ValueError: a core named 'doc_toy' is already registered (Toy); pass replace=True to replace it
        >>> unregister_core("doc_toy") is Toy, "doc_toy" in list_cores()
        (True, False)
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a core name must be an identifier string, got name={name!r}")

    def decorate(cls: type[Core]) -> type[Core]:
        if not (isinstance(cls, type) and issubclass(cls, Core)):
            raise TypeError(f"register_core({name!r}) decorates Core subclasses, got {cls!r}")
        old = _REGISTRY.get(name)
        if old is not None and not replace:
            raise ValueError(
                f"a core named {name!r} is already registered ({old.__name__}); "
                "pass replace=True to replace it"
            )
        _REGISTRY[name] = cls
        cls.core_name = name
        return cls

    return decorate


def unregister_core(name: str) -> type[Core]:
    """Remove a registered core and return its class (e.g. a test's toy core).

    Examples:
        >>> unregister_core("nonexistent")
        Traceback (most recent call last):
        ...
        ValueError: unknown core='nonexistent'; choose one of ('gruode', 'gru', 'lstm', 'mlp'), or register one with torchrl_gruode.cores.register_core
    """
    cls = get_core(name)
    del _REGISTRY[name]
    return cls


def get_core(name: str) -> type[Core]:
    """The core class registered under ``name``.

    Examples:
        >>> get_core("gru").__name__
        'GRUCore'
        >>> get_core("transformer")
        Traceback (most recent call last):
        ...
        ValueError: unknown core='transformer'; choose one of ('gruode', 'gru', 'lstm', 'mlp'), or register one with torchrl_gruode.cores.register_core
    """
    cls = _REGISTRY.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ValueError(
            f"unknown core={name!r}; choose one of {list_cores()}, or register one with "
            "torchrl_gruode.cores.register_core"
        )
    return cls


def list_cores() -> tuple[str, ...]:
    """Names of the registered cores, in registration order (the built-in four first).

    Examples:
        >>> list_cores()[:4]
        ('gruode', 'gru', 'lstm', 'mlp')
    """
    return tuple(_REGISTRY)


class _CoreNames:
    """A live, tuple-like view of the registered core names (``name in CORES``)."""

    def __contains__(self, name) -> bool:
        return name in list_cores()

    def __iter__(self) -> Iterator[str]:
        return iter(list_cores())

    def __len__(self) -> int:
        return len(list_cores())

    def __getitem__(self, i):
        return list_cores()[i]

    def __eq__(self, other) -> bool:
        return tuple(self) == tuple(other)

    def __hash__(self) -> int:
        return hash(tuple(self))

    def __repr__(self) -> str:
        return repr(list_cores())


CORES = _CoreNames()
"""The registered core names, kept up to date as cores register (behaves as a tuple)."""
