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
