"""ODE solvers for the hidden-state flow of the GRU-ODE encoder.

:func:`odesolve` integrates an autonomous ODE ``dy/dt = func(y)`` over an interval
``dt`` that may differ per sample (each row of ``y0`` its own interval, as
irregular observation times need). Solvers are picked by name from
:data:`SOLVERS`: four explicit fixed-grid Runge-Kutta schemes written here
(``euler``, ``midpoint``, ``heun``, ``rk4``) and the adaptive ``dopri5`` of
torchdiffeq (optional dependency).

The fixed-grid schemes are written by hand rather than taken from torchdiffeq
because torchdiffeq integrates every sample over one shared time grid: per-sample
intervals would need the ``s in [0, 1]`` rescaling below plus its per-call
overhead, and the encoder's hot loop calls these once per time step.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

__all__ = ["SOLVERS", "FixedGridSolver", "Euler", "Midpoint", "Heun", "RK4", "Dopri5", "odesolve"]


def _axpy(y: Tensor, h: float | Tensor, k: Tensor) -> Tensor:
    """``y + h * k`` with ``h`` a float or a per-sample tensor."""
    if isinstance(h, Tensor):
        return torch.addcmul(y, h, k)
    return torch.add(y, k, alpha=h)


class FixedGridSolver:
    """Base class of explicit fixed-grid solvers: one :meth:`step` hook each.

    ``step(func, y, h)`` advances ``y`` by one step of size ``h`` (a float or a
    tensor broadcastable to ``y``). :func:`odesolve` calls it ``steps`` times with
    ``h = dt / steps``.

    Attributes:
        order: the global order of accuracy (the error shrinks as ``h ** order``).

    Examples:
        >>> import torch
        >>> y = Euler().step(lambda y: -y, torch.ones(2, 1), 0.1)
        >>> torch.allclose(y, torch.full((2, 1), 0.9))
        True
    """

    order: int = 0
    adaptive: bool = False

    def step(self, func: Callable[[Tensor], Tensor], y: Tensor, h: float | Tensor) -> Tensor:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class Euler(FixedGridSolver):
    """Forward Euler, ``y + h f(y)``: first order, one evaluation per step.

    Examples:
        >>> import torch
        >>> Euler().step(lambda y: 2 * y, torch.ones(1), 0.5)
        tensor([2.])
    """

    order = 1

    def step(self, func, y, h):
        return _axpy(y, h, func(y))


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


class Dopri5(FixedGridSolver):
    """Adaptive Dormand-Prince 5(4) through ``torchdiffeq.odeint``.

    Per-sample intervals share one grid by integrating over ``s in [0, 1]`` with
    ``dy/ds = dt * func(y)``. ``steps`` is ignored (the step size is adaptive);
    ``rtol``/``atol`` set the tolerances.

    Examples:
        >>> import torch
        >>> y = odesolve(lambda y: -y, torch.ones(1, 1), 1.0, method="dopri5")
        >>> abs(y.item() - math.exp(-1.0)) < 1e-5
        True
    """

    order = 5
    adaptive = True

    def __init__(self, rtol: float = 1e-6, atol: float = 1e-8):
        self.rtol = rtol
        self.atol = atol

    def solve(self, func, y0: Tensor, dt: float | Tensor, rtol=None, atol=None) -> Tensor:
        try:
            from torchdiffeq import odeint
        except ImportError as err:  # pragma: no cover - depends on the environment
            raise ImportError(
                "method='dopri5' needs torchdiffeq: pip install torchdiffeq "
                "(or pick a fixed-grid method: euler, midpoint, heun, rk4)"
            ) from err
        grid = torch.tensor([0.0, 1.0], dtype=y0.dtype, device=y0.device)

        def rescaled(s, y):
            return dt * func(y)

        out = odeint(
            rescaled,
            y0,
            grid,
            method="dopri5",
            rtol=self.rtol if rtol is None else rtol,
            atol=self.atol if atol is None else atol,
        )
        return out[-1]


SOLVERS: dict[str, FixedGridSolver] = {
    "euler": Euler(),
    "midpoint": Midpoint(),
    "heun": Heun(),
    "rk4": RK4(),
    "dopri5": Dopri5(),
}
"""Solvers by name, as configs and constructors accept them."""


def get_solver(method: str) -> FixedGridSolver:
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
    transform runs (the check would branch on its values).

    Examples:
        >>> check_dt(0.1)
        0.1
        >>> check_dt(-1.0)
        Traceback (most recent call last):
        ...
        ValueError: dt must be finite and >= 0, got dt=-1.0
    """
    if isinstance(dt, Tensor):
        if torch.compiler.is_compiling() or torch._C._are_functorch_transforms_active():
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

    Args:
        func: the vector field, ``y -> dy/dt`` (autonomous; e.g. an ``nn.Module``).
        y0: the initial value, shape ``[..., D]``.
        dt: the interval, a float or a tensor broadcastable to ``y0[..., :1]`` so
            that each sample has its own interval. Must be finite and >= 0.

    Keyword Args:
        method: a key of :data:`SOLVERS` (``euler``, ``midpoint``, ``heun``,
            ``rk4``, ``dopri5``).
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
    if isinstance(solver, Dopri5):
        return solver.solve(func, y0, dt, rtol=rtol, atol=atol)
    h = dt / steps if steps > 1 else dt
    y = y0
    for _ in range(steps):
        y = solver.step(func, y, h)
    return y
