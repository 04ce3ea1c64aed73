"""Solvers against closed forms, their convergence order, torchdiffeq, and bad input."""

from __future__ import annotations

import math

import pytest
import torch
import torchdiffeq

from torchrl_gruode.ode import SOLVERS, odesolve

FIXED = {"euler": 1, "midpoint": 2, "heun": 2, "rk4": 4}


def oscillator(y):
    """Harmonic oscillator x'' = -x as a first-order system."""
    return torch.stack([y[..., 1], -y[..., 0]], -1)


def oscillator_exact(y0, t):
    c, s = torch.cos(t), torch.sin(t)
    x0, v0 = y0[..., 0:1], y0[..., 1:2]
    return torch.cat([x0 * c + v0 * s, -x0 * s + v0 * c], -1)


@pytest.mark.parametrize("method", list(SOLVERS))
def test_exponential_decay_matches_closed_form(method):
    y0 = torch.tensor([[1.0], [2.0], [-3.0]], dtype=torch.float64)
    y1 = odesolve(lambda y: -0.7 * y, y0, 1.5, method=method, steps=64)
    tol = {"euler": 2e-2, "midpoint": 1e-4, "heun": 1e-4, "rk4": 1e-9, "dopri5": 1e-6}[method]
    torch.testing.assert_close(y1, y0 * math.exp(-0.7 * 1.5), atol=tol, rtol=0)


@pytest.mark.parametrize("method", list(SOLVERS))
def test_harmonic_oscillator_matches_closed_form(method):
    y0 = torch.tensor([[1.0, 0.0], [0.3, -0.5]], dtype=torch.float64)
    y1 = odesolve(oscillator, y0, 2.0, method=method, steps=200)
    exact = oscillator_exact(y0, torch.tensor(2.0, dtype=torch.float64))
    tol = {"euler": 3e-2, "midpoint": 1e-4, "heun": 1e-4, "rk4": 1e-9, "dopri5": 1e-6}[method]
    torch.testing.assert_close(y1, exact, atol=tol, rtol=0)


@pytest.mark.parametrize("method,order", list(FIXED.items()))
def test_observed_convergence_order(method, order):
    y0 = torch.tensor([[1.0, 0.5]], dtype=torch.float64)
    exact = oscillator_exact(y0, torch.tensor(1.0, dtype=torch.float64))
    errors = [
        (odesolve(oscillator, y0, 1.0, method=method, steps=n) - exact).norm().item()
        for n in (16, 32, 64)
    ]
    for coarse, fine in zip(errors, errors[1:]):
        ratio = coarse / fine
        assert ratio == pytest.approx(2**order, rel=0.15), (method, errors)


def test_per_sample_intervals_equal_separate_solves():
    torch.manual_seed(0)
    y0 = torch.randn(4, 3, dtype=torch.float64)
    dt = torch.tensor([[0.0], [0.1], [0.5], [1.3]], dtype=torch.float64)
    func = torch.nn.Sequential(torch.nn.Linear(3, 3), torch.nn.Tanh()).double()
    for method in SOLVERS:
        together = odesolve(func, y0, dt, method=method, steps=4)
        # dopri5 adapts one shared grid, so rows agree to its tolerance only
        tol = 1e-5 if method == "dopri5" else 1e-12
        for i in range(4):
            alone = odesolve(func, y0[i : i + 1], dt[i].item(), method=method, steps=4)
            torch.testing.assert_close(together[i : i + 1], alone, atol=tol, rtol=tol)
        torch.testing.assert_close(together[0], y0[0])  # a zero interval changes nothing


@pytest.mark.parametrize("ours,theirs", [("euler", "euler"), ("midpoint", "midpoint")])
def test_fixed_grid_agrees_with_torchdiffeq_step_for_step(ours, theirs):
    torch.manual_seed(1)
    func = torch.nn.Sequential(
        torch.nn.Linear(5, 16), torch.nn.Tanh(), torch.nn.Linear(16, 5)
    ).double()
    y0 = torch.randn(7, 5, dtype=torch.float64)
    grid = torch.tensor([0.0, 0.8], dtype=torch.float64)
    ref = torchdiffeq.odeint(lambda t, y: func(y), y0, grid, method=theirs, options={"step_size": 0.1})[-1]
    torch.testing.assert_close(odesolve(func, y0, 0.8, method=ours, steps=8), ref)


@pytest.mark.parametrize("method", ["heun", "rk4"])
def test_neural_ode_agrees_with_torchdiffeq_dopri5(method):
    torch.manual_seed(2)
    func = torch.nn.Sequential(
        torch.nn.Linear(5, 16), torch.nn.Tanh(), torch.nn.Linear(16, 5)
    ).double()
    y0 = torch.randn(7, 5, dtype=torch.float64)
    grid = torch.tensor([0.0, 0.8], dtype=torch.float64)
    ref = torchdiffeq.odeint(lambda t, y: func(y), y0, grid, method="dopri5", rtol=1e-10, atol=1e-12)[-1]
    torch.testing.assert_close(odesolve(func, y0, 0.8, method=method, steps=100), ref, atol=1e-5, rtol=0)


def test_dopri5_per_sample_intervals():
    y0 = torch.ones(3, 1, dtype=torch.float64)
    dt = torch.tensor([[0.2], [1.0], [2.5]], dtype=torch.float64)
    torch.testing.assert_close(odesolve(lambda y: -y, y0, dt, method="dopri5"), torch.exp(-dt), atol=1e-6, rtol=0)


def test_gradients_flow_through_every_fixed_solver():
    func = torch.nn.Linear(3, 3)
    for method in FIXED:
        func.zero_grad()
        y0 = torch.randn(2, 3, requires_grad=True)
        odesolve(func, y0, 0.3, method=method, steps=2).sum().backward()
        assert y0.grad is not None and func.weight.grad.abs().sum() > 0


def test_unknown_method_lists_choices():
    with pytest.raises(ValueError, match=r"method='rk45'.*\['euler', 'midpoint', 'heun', 'rk4', 'dopri5'\]"):
        odesolve(lambda y: y, torch.ones(1), 0.1, method="rk45")


@pytest.mark.parametrize("dt", [-0.1, float("nan"), float("inf")])
def test_bad_float_interval(dt):
    with pytest.raises(ValueError, match=r"dt must be finite and >= 0, got dt="):
        odesolve(lambda y: y, torch.ones(1), dt)


def test_bad_tensor_interval_names_offending_values():
    dt = torch.tensor([[0.1], [-0.5], [float("nan")]])
    with pytest.raises(ValueError, match=r"offending values \[-0.5, nan\]"):
        odesolve(lambda y: y, torch.ones(3, 1), dt)


@pytest.mark.parametrize("steps", [0, -2, 1.5, True])
def test_bad_steps(steps):
    with pytest.raises(ValueError, match="steps must be an integer >= 1, got steps="):
        odesolve(lambda y: y, torch.ones(1), 0.1, steps=steps)


# ------------------------------------------------ the hierarchy and the registry


def test_every_solver_is_fixed_grid_or_adaptive_with_one_solve():
    from torchrl_gruode.ode import AdaptiveSolver, FixedGridSolver, Solver

    for name, solver in SOLVERS.items():
        assert isinstance(solver, Solver) and solver.name == name
        assert isinstance(solver, FixedGridSolver) != isinstance(solver, AdaptiveSolver), name
        assert solver.adaptive == isinstance(solver, AdaptiveSolver)
    assert [n for n, s in SOLVERS.items() if s.adaptive] == ["dopri5"]


def test_only_euler_declares_the_fused_scan():
    """The fused GRU-ODE scan is Euler with ``steps`` sub-steps; the others say None."""
    assert {n: s.fused_scan_steps(3) for n, s in SOLVERS.items()} == {
        "euler": 3, "midpoint": None, "heun": None, "rk4": None, "dopri5": None,
    }  # fmt: skip


@pytest.mark.parametrize("method", list(FIXED))
def test_fixed_grid_solvers_run_on_numpy_arrays_as_on_tensors(method):
    """The acting path steps the ODE in NumPy with the same solver objects."""
    import numpy as np

    from torchrl_gruode.ode import get_solver

    solver = get_solver(method)
    assert solver.supports_arrays
    w = torch.randn(4, 4, dtype=torch.float64)
    y0 = torch.randn(3, 4, dtype=torch.float64)
    dt = torch.tensor([[0.1], [0.0], [0.7]], dtype=torch.float64)
    ref = solver.solve(lambda y: torch.tanh(y @ w), y0, dt, steps=3)
    arr = solver.solve(lambda y: np.tanh(y @ w.numpy()), y0.numpy(), dt.numpy(), steps=3)
    assert isinstance(arr, np.ndarray)
    torch.testing.assert_close(torch.from_numpy(arr), ref, atol=1e-12, rtol=0)


def test_fixed_grid_solve_steps_with_dt_over_steps():
    """solve divides the interval once (step_size) and hands each step hook that size."""
    from torchrl_gruode.ode import FixedGridSolver, step_size

    class Recording(FixedGridSolver):
        def __init__(self):
            self.sizes = []

        def step(self, func, y, h):
            self.sizes.append(h)
            return y + h * func(y)

    solver = Recording()
    y = solver.solve(lambda y: torch.ones_like(y), torch.zeros(1), 0.6, steps=3)
    assert solver.sizes == [0.6 / 3] * 3 and step_size(0.6, 3) == 0.6 / 3
    torch.testing.assert_close(y, torch.full((1,), 0.6))
    dt = torch.tensor([[0.3], [0.9]])
    solver.sizes.clear()
    solver.solve(lambda y: y, torch.ones(2, 1), dt, steps=1)
    assert solver.sizes[0] is dt  # one step: the interval itself, not divided


def test_a_solver_registered_from_outside_is_found_by_name_and_used_by_the_cell():
    """An independent reference: Ralston's second-order scheme written out by hand."""
    from torchrl_gruode.modules import GRUODECell
    from torchrl_gruode.ode import FixedGridSolver, get_solver, register_solver

    @register_solver("test_ralston")
    class Ralston(FixedGridSolver):
        order = 2

        def step(self, func, y, h):
            k1 = func(y)
            k2 = func(y + h * (2.0 / 3.0) * k1)
            return y + h * (0.25 * k1 + 0.75 * k2)

    try:
        assert get_solver("test_ralston").name == "test_ralston"
        y0 = torch.tensor([[1.0, 0.5]], dtype=torch.float64)
        exact = oscillator_exact(y0, torch.tensor(1.0, dtype=torch.float64))
        errors = [
            (odesolve(oscillator, y0, 1.0, method="test_ralston", steps=n) - exact).norm().item()
            for n in (16, 32)
        ]
        assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.15)  # second order
        cell = GRUODECell(3, 4, method="test_ralston", steps=2).double()
        assert not cell.uses_fused_scan  # it declares no fused path: the reference loop
        x, h = torch.randn(2, 3, dtype=torch.float64), torch.randn(2, 4, dtype=torch.float64)
        h_tilde = cell.gru_cell(x, h)
        f = cell.ode_func
        expected = h_tilde
        for _ in range(2):
            k1 = f(expected)
            k2 = f(expected + 0.05 * (2.0 / 3.0) * k1)
            expected = expected + 0.05 * (0.25 * k1 + 0.75 * k2)
        torch.testing.assert_close(cell(x, h, 0.1), expected)
        with pytest.raises(ValueError, match="a solver named 'test_ralston' is already registered"):
            register_solver("test_ralston")(Ralston)
    finally:
        del SOLVERS["test_ralston"]


def test_register_solver_errors_name_the_bad_value():
    from torchrl_gruode.ode import register_solver

    with pytest.raises(ValueError, match="name='not a name'"):
        register_solver("not a name")
    match = r"register_solver\('x'\) decorates Solver subclasses, got <class 'int'>"
    with pytest.raises(TypeError, match=match):
        register_solver("x")(int)


def test_no_solver_name_is_tested_outside_ode_py():
    """The fused path is declared by the solver: nothing compares a method with a name."""
    import ast
    from pathlib import Path

    import torchrl_gruode

    package = Path(torchrl_gruode.__file__).parent
    files = [package / "agents.py"]
    for pattern in ("modules/*.py", "cores/*.py", "training/*.py", "algorithms/*.py"):
        files += package.glob(pattern)
    hits = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare | ast.MatchValue):
                for sub in ast.walk(node):
                    if isinstance(sub, ast.Constant) and sub.value in SOLVERS:
                        hits.append(f"{path.name}:{sub.lineno} {sub.value!r}")
    assert hits == []
