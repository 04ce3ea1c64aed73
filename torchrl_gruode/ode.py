"""ODE solvers for the hidden-state flow of the GRU-ODE encoder.

:func:`odesolve` integrates an autonomous ODE ``dy/dt = func(y)`` over an interval
``dt`` that may differ per sample (each row of ``y0`` its own interval, as
irregular observation times need). Every solver is a :class:`Solver` with one
polymorphic :meth:`Solver.solve`; there are two kinds:

* :class:`FixedGridSolver`: ``steps`` equal sub-steps of ``dt / steps`` (the
  division is :func:`step_size`, done here only), one :meth:`~FixedGridSolver.step`
  hook each: ``euler``, ``midpoint``, ``heun``, ``rk4``, written here. They run on
  torch tensors and on NumPy arrays alike (the batch-1 acting path steps in NumPy);
* :class:`AdaptiveSolver`: an adaptive step size to tolerances ``rtol``/``atol``
  (``steps`` ignored): ``dopri5``, through torchdiffeq (an optional dependency).

Solvers are found by name in :data:`SOLVERS` (:func:`get_solver`); add one from
any package with :func:`register_solver`. A solver declares whether the GRU-ODE's
fused sequence scan can run it (:meth:`Solver.fused_scan_steps`; only Euler can), so
no caller tests a solver's name.

Validation happens once, at the entry point: :func:`odesolve` (and the modules'
entries) check ``dt`` with :func:`check_dt` and ``steps`` with :func:`check_steps`;
:meth:`Solver.solve` trusts its arguments (the encoder's time loop calls it).

The fixed-grid schemes are written by hand rather than taken from torchdiffeq
because torchdiffeq integrates every sample over one shared time grid: per-sample
intervals would need the ``s in [0, 1]`` rescaling below plus its per-call
overhead, and the encoder's hot loop calls these once per time step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import torch
from torch import Tensor

__all__ = [
    "DEFAULT_DT",
    "SOLVERS",
    "AdaptiveSolver",
    "Dopri5",
    "Euler",
    "FixedGridSolver",
    "Heun",
    "Midpoint",
    "RK4",
    "Solver",
    "check_dt",
    "check_steps",
    "get_solver",
    "odesolve",
    "register_solver",
    "step_size",
    "tracing",
]

DEFAULT_DT = 0.1
"""The constant interval of the paper's regular tasks: the default ``dt`` of every
module, core and encoder that integrates over time (stated here only)."""

#: An array the solvers step: a torch tensor, or a NumPy array on the acting path.
Array = Any


def tracing() -> bool:
    """Whether the call is traced by ``torch.compile`` or transformed by ``torch.func``.

    Then no data-dependent Python branch (``bool(tensor)``, ``.numpy()``) may run, so
    value checks are skipped (they run in eager calls).

    Examples:
        >>> tracing()
        False
    """
    if torch.compiler.is_compiling():
        return True
    return torch._C._are_functorch_transforms_active()


def _axpy(y: Array, h: float | Array, k: Array, out: Tensor | None = None) -> Array:
    """``y + h * k`` with ``h`` a float or a per-sample array (into ``out`` when given)."""
    if not isinstance(y, Tensor):  # NumPy arrays (the acting fast path)
        return y + h * k
    if isinstance(h, Tensor):
        return torch.addcmul(y, h, k, out=out)
    return torch.add(y, k, alpha=h, out=out)


def step_size(dt: float | Array, steps: int) -> float | Array:
    """The sub-step of a fixed grid, ``dt / steps``: the one place an interval is divided.

    Examples:
        >>> step_size(0.3, 3), step_size(0.1, 1)
        (0.09999999999999999, 0.1)
    """
    return dt / steps if steps > 1 else dt


class Solver:
    """Base class of the ODE solvers: one polymorphic :meth:`solve`.

    Attributes:
        name: the name it is registered under (:func:`register_solver`).
        order: the global order of accuracy (the error shrinks as ``h ** order``).
        adaptive: whether the step size adapts (``steps`` is then ignored).
        supports_arrays: whether :meth:`solve` also runs on NumPy arrays (the
            batch-1 acting path steps the ODE in NumPy when it does).

    Examples:
        >>> import torch
        >>> solver = get_solver("euler")
        >>> y = solver.solve(lambda y: -y, torch.ones(2, 1), 0.2, steps=2)
        >>> torch.allclose(y, torch.full((2, 1), 0.81)), solver.fused_scan_steps(2)
        (True, 2)
        >>> get_solver("rk4").fused_scan_steps(2) is None
        True
    """

    name: ClassVar[str] = ""
    order: ClassVar[int] = 0
    adaptive: ClassVar[bool] = False
    supports_arrays: ClassVar[bool] = False

    def solve(
        self,
        func: Callable[[Array], Array],
        y0: Array,
        dt: float | Array,
        *,
        steps: int = 1,
        rtol: float | None = None,
        atol: float | None = None,
    ) -> Array:
        """``y(dt)`` from ``y(0) = y0`` under ``dy/dt = func(y)``; arguments already validated.

        Args:
            func: the vector field ``y -> dy/dt``.
            y0: the initial value ``[..., D]``.
            dt: the interval, a float or broadcastable to ``y0[..., :1]``.

        Keyword Args:
            steps: sub-steps of a fixed grid (ignored by adaptive solvers).
            rtol, atol: tolerances of adaptive solvers (ignored by fixed grids).
        """
        raise NotImplementedError(f"{type(self).__name__} must implement solve")

    def fused_scan_steps(self, steps: int) -> int | None:
        """Euler sub-steps per interval of the fused GRU-ODE scan that equal this solver
        with ``steps`` sub-steps, or ``None`` when the scan cannot run it (the default)."""
        return None

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class FixedGridSolver(Solver):
    """Base class of explicit fixed-grid solvers: one :meth:`step` hook each.

    ``step(func, y, h)`` advances ``y`` by one step of size ``h`` (a float or an
    array broadcastable to ``y``); :meth:`solve` calls it ``steps`` times with
    ``h = step_size(dt, steps)``. Steps are written with ``+``, ``*`` and
    :func:`_axpy` only, so they run on torch tensors and NumPy arrays.

    Examples:
        >>> import torch
        >>> y = Euler().step(lambda y: -y, torch.ones(2, 1), 0.1)
        >>> torch.allclose(y, torch.full((2, 1), 0.9))
        True
        >>> import numpy as np
        >>> RK4().solve(lambda y: -y, np.ones(1), 1.0, steps=4).round(4)  # exp(-1) = 0.3679
        array([0.3679])
    """

    supports_arrays = True

    def step(self, func: Callable[[Array], Array], y: Array, h: float | Array) -> Array:
        """One step of size ``h`` from ``y``."""
        raise NotImplementedError(f"{type(self).__name__} must implement step")

    def solve(self, func, y0, dt, *, steps=1, rtol=None, atol=None):
        """``steps`` calls of :meth:`step` with ``h = dt / steps``."""
        h = step_size(dt, steps)
        y = y0
        for _ in range(steps):
            y = self.step(func, y, h)
        return y


class AdaptiveSolver(Solver):
    """Base class of adaptive solvers: tolerances instead of a step count.

    The default :meth:`solve` calls ``torchdiffeq.odeint`` with
    :attr:`torchdiffeq_method`; per-sample intervals share one grid by integrating
    over ``s in [0, 1]`` with ``dy/ds = dt * func(y)``.

    Args:
        rtol, atol: the default tolerances (a call's own override them).

    Examples:
        >>> import torch
        >>> y = odesolve(lambda y: -y, torch.ones(1, 1), 1.0, method="dopri5")
        >>> abs(y.item() - math.exp(-1.0)) < 1e-5
        True
    """

    adaptive = True
    torchdiffeq_method: ClassVar[str] = ""

    def __init__(self, rtol: float = 1e-6, atol: float = 1e-8):
        self.rtol = rtol
        self.atol = atol

    def solve(self, func, y0, dt, *, steps=1, rtol=None, atol=None):
        """``torchdiffeq.odeint`` over the rescaled interval (``steps`` is ignored)."""
        try:
            from torchdiffeq import odeint
        except ImportError as err:  # pragma: no cover - depends on the environment
            fixed = [n for n, s in SOLVERS.items() if not s.adaptive]
            raise ImportError(
                f"method={self.name!r} needs torchdiffeq: pip install torchdiffeq "
                f"(or pick a fixed-grid method: {fixed})"
            ) from err
        grid = torch.tensor([0.0, 1.0], dtype=y0.dtype, device=y0.device)

        def rescaled(s, y):
            return dt * func(y)

        out = odeint(
            rescaled,
            y0,
            grid,
            method=self.torchdiffeq_method,
            rtol=self.rtol if rtol is None else rtol,
            atol=self.atol if atol is None else atol,
        )
        return out[-1]


# ---------------------------------------------------------------- registry
SOLVERS: dict[str, Solver] = {}
"""Solvers by name, as configs and constructors accept them (:func:`register_solver` adds)."""


def register_solver(name: str, *, replace: bool = False) -> Callable[[type[Solver]], type[Solver]]:
    """Class decorator: register an instance of a :class:`Solver` subclass as ``method=name``.

    Args:
        name: the solver's name (``odesolve(..., method=name)``, ``encoder.method=name``).

    Keyword Args:
        replace: allow replacing a solver already registered under ``name``.

    Examples:
        >>> import torch
        >>> @register_solver("doc_ralston")
        ... class Ralston(FixedGridSolver):  # second order, weights 1/4 and 3/4
        ...     order = 2
        ...     def step(self, func, y, h):
        ...         k1 = func(y)
        ...         return _axpy(y, h * 0.25, k1 + 3.0 * func(_axpy(y, h * (2 / 3), k1)))
        >>> y = odesolve(lambda y: y, torch.ones(1), 1.0, method="doc_ralston")
        >>> round(y.item(), 4), get_solver("doc_ralston").name
        (2.5, 'doc_ralston')
        >>> register_solver("doc_ralston")(Ralston)
        Traceback (most recent call last):
        ...
        ValueError: a solver named 'doc_ralston' is already registered (Ralston); pass replace=True to replace it
        >>> del SOLVERS["doc_ralston"]
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a solver name must be an identifier string, got name={name!r}")

    def decorate(cls: type[Solver]) -> type[Solver]:
        if not (isinstance(cls, type) and issubclass(cls, Solver)):
            raise TypeError(f"register_solver({name!r}) decorates Solver subclasses, got {cls!r}")
        old = SOLVERS.get(name)
        if old is not None and not replace:
            raise ValueError(
                f"a solver named {name!r} is already registered ({type(old).__name__}); "
                "pass replace=True to replace it"
            )
        cls.name = name
        SOLVERS[name] = cls()
        return cls

    return decorate


def get_solver(method: str) -> Solver:
    """Look a solver up by name; unknown names raise a ``ValueError`` listing the choices.

    Examples:
        >>> get_solver("rk4")
        RK4()
        >>> get_solver("rk5")
        Traceback (most recent call last):
        ...
        ValueError: unknown ODE solver method='rk5'; choose one of ['euler', 'midpoint', 'heun', 'rk4', 'dopri5']
    """
    try:
        return SOLVERS[method]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown ODE solver method={method!r}; choose one of {list(SOLVERS)}"
        ) from None


# ------------------------------------------------------------ the solvers
@register_solver("euler")
class Euler(FixedGridSolver):
    """Forward Euler, ``y + h f(y)``: first order, one evaluation per step.

    The one Euler rule of the package: :func:`odesolve`, the GRU-ODE cell, the
    acting path (through :meth:`solve`) and the fused scan (through :meth:`update`,
    with the slope it computes itself) all apply it.

    Examples:
        >>> import torch
        >>> Euler().step(lambda y: 2 * y, torch.ones(1), 0.5)
        tensor([2.])
    """

    order = 1

    @staticmethod
    def update(y: Array, h: float | Array, slope: Array, out: Tensor | None = None) -> Array:
        """The Euler update ``y + h * slope`` given the slope (into ``out`` when given)."""
        return _axpy(y, h, slope, out)

    def step(self, func, y, h):
        return self.update(y, h, func(y))

    def fused_scan_steps(self, steps: int) -> int:
        """The fused scan runs exactly this scheme: ``steps`` Euler sub-steps."""
        return steps


@register_solver("midpoint")
class Midpoint(FixedGridSolver):
    """Explicit midpoint rule: second order, two evaluations per step.

    Examples:
        >>> import torch
        >>> Midpoint().step(lambda y: y, torch.ones(1), 1.0)
        tensor([2.5000])
    """

    order = 2

    def step(self, func, y, h):
        half = h * 0.5
        return _axpy(y, h, func(_axpy(y, half, func(y))))


@register_solver("heun")
class Heun(FixedGridSolver):
    """Heun's method (explicit trapezoid): second order, two evaluations per step.

    Examples:
        >>> import torch
        >>> Heun().step(lambda y: y, torch.ones(1), 1.0)
        tensor([2.5000])
    """

    order = 2

    def step(self, func, y, h):
        k1 = func(y)
        k2 = func(_axpy(y, h, k1))
        return _axpy(y, h * 0.5, k1 + k2)


@register_solver("rk4")
class RK4(FixedGridSolver):
    """The classic fourth-order Runge-Kutta scheme, four evaluations per step.

    Examples:
        >>> import torch
        >>> y = RK4().step(lambda y: y, torch.ones(1), 1.0)
        >>> round(y.item(), 6)  # 1 + 1 + 1/2 + 1/6 + 1/24
        2.708333
    """

    order = 4

    def step(self, func, y, h):
        half = h * 0.5
        k1 = func(y)
        k2 = func(_axpy(y, half, k1))
        k3 = func(_axpy(y, half, k2))
        k4 = func(_axpy(y, h, k3))
        return _axpy(y, h / 6.0, k1 + 2.0 * (k2 + k3) + k4)


@register_solver("dopri5")
class Dopri5(AdaptiveSolver):
    """Adaptive Dormand-Prince 5(4) through ``torchdiffeq.odeint``.

    ``steps`` is ignored (the step size is adaptive); ``rtol``/``atol`` set the
    tolerances (defaults 1e-6 / 1e-8).

    Examples:
        >>> import torch
        >>> y0 = torch.ones(1, 1, dtype=torch.float64)
        >>> y = Dopri5(rtol=1e-9, atol=1e-10).solve(lambda y: -y, y0, 2.0)
        >>> abs(y.item() - math.exp(-2.0)) < 1e-9
        True
    """

    order = 5
    torchdiffeq_method = "dopri5"


# ------------------------------------------------------------- validation
def check_steps(steps: int) -> int:
    """Validate the number of solver sub-steps (an integer >= 1).

    Examples:
        >>> check_steps(3)
        3
        >>> check_steps(0)
        Traceback (most recent call last):
        ...
        ValueError: steps must be an integer >= 1, got steps=0
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got steps={steps!r}")
    return steps


def check_dt(dt: float | Tensor) -> float | Tensor:
    """Validate an interval: finite and >= 0 (a float or every entry of a tensor).

    A tensor is not checked while ``torch.compile`` traces or a ``torch.func``
    transform runs (:func:`tracing`: the check would branch on its values).

    Examples:
        >>> check_dt(0.1)
        0.1
        >>> check_dt(-1.0)
        Traceback (most recent call last):
        ...
        ValueError: dt must be finite and >= 0, got dt=-1.0
    """
    if isinstance(dt, Tensor):
        if tracing():
            return dt  # a traced graph cannot branch on values: checked in eager calls
        if dt.device.type == "cpu" and dt.dtype in (torch.float32, torch.float64):
            a = dt.detach().numpy()  # one NumPy pass: cheaper than five small torch ops
            ok = bool(((a >= 0) & (a < math.inf)).all())  # NaN fails both comparisons
        else:
            ok = bool(((dt >= 0) & (dt < math.inf)).all())
        if not ok:
            bad = ~torch.isfinite(dt) | (dt < 0)
            raise ValueError(
                "dt must be finite and >= 0 everywhere, got offending values "
                f"{dt[bad].flatten()[:5].tolist()} (of a tensor of shape {tuple(dt.shape)})"
            )
        return dt
    if isinstance(dt, bool) or not isinstance(dt, (int, float)):
        raise ValueError(f"dt must be a float or a tensor, got dt={dt!r}")
    if not math.isfinite(dt) or dt < 0:
        raise ValueError(f"dt must be finite and >= 0, got dt={dt!r}")
    return float(dt)


def odesolve(
    func: Callable[[Tensor], Tensor],
    y0: Tensor,
    dt: float | Tensor,
    *,
    method: str = "euler",
    steps: int = 1,
    rtol: float | None = None,
    atol: float | None = None,
) -> Tensor:
    """Integrate ``dy/dt = func(y)`` from ``y0`` over the interval ``dt``.

    The checked entry point: validates ``method``, ``steps`` and ``dt``, then calls
    the solver's :meth:`Solver.solve`.

    Args:
        func: the vector field, ``y -> dy/dt`` (autonomous; e.g. an ``nn.Module``).
        y0: the initial value, shape ``[..., D]``.
        dt: the interval, a float or a tensor broadcastable to ``y0[..., :1]`` so
            that each sample has its own interval. Must be finite and >= 0.

    Keyword Args:
        method: a key of :data:`SOLVERS` (``euler``, ``midpoint``, ``heun``,
            ``rk4``, ``dopri5``, or one added with :func:`register_solver`).
        steps: number of equal sub-steps of a fixed-grid method (``dt / steps``
            each); ignored by the adaptive ``dopri5``.
        rtol, atol: tolerances of ``dopri5`` (defaults 1e-6 / 1e-8).

    Returns:
        ``y(dt)``, same shape as ``y0``.

    Raises:
        ValueError: unknown ``method``, ``steps < 1``, or a negative or
            non-finite ``dt``.

    Examples:
        >>> import torch
        >>> y0 = torch.ones(3, 1)
        >>> dt = torch.tensor([[0.0], [0.5], [1.0]])  # one interval per row
        >>> y1 = odesolve(lambda y: -y, y0, dt, method="rk4", steps=8)
        >>> torch.allclose(y1, torch.exp(-dt), atol=1e-6)
        True
        >>> odesolve(lambda y: -y, y0, 0.1, method="foo")
        Traceback (most recent call last):
        ...
        ValueError: unknown ODE solver method='foo'; choose one of ['euler', 'midpoint', 'heun', 'rk4', 'dopri5']
    """
    solver = get_solver(method)
    check_steps(steps)
    dt = check_dt(dt)
    return solver.solve(func, y0, dt, steps=steps, rtol=rtol, atol=atol)
