"""GRUODEModule under torch.compile: one graph (fullgraph=True), no recompiles, eager results.

Tiny shapes: the compiled recurrent pass holds the fused scan as one custom
operator, so compile time does not grow with the sequence length.
"""

from __future__ import annotations

import time

import pytest
import torch
from tensordict import TensorDict
from torchrl.modules import set_recurrent_mode

from torchrl_gruode.modules import GRUODEModule
from torchrl_gruode.modules._gruode_scan import _scan_backward_op, _scan_op

B, T, I, H = 3, 6, 3, 4


def fresh(seed):
    g = torch.Generator().manual_seed(seed)
    is_init = torch.rand(B, T, 1, generator=g) < 0.3
    return (torch.randn(B, T, I, generator=g), torch.rand(B, T, 1, generator=g) * 0.2, is_init,
            torch.randn(B, T, 1, H, generator=g))  # fmt: skip


def test_custom_ops_pass_opcheck():
    g = torch.Generator().manual_seed(0)
    xw = torch.randn(T, B, 3 * H, generator=g, dtype=torch.float64, requires_grad=True)
    h0 = torch.randn(B, H, generator=g, dtype=torch.float64, requires_grad=True)
    keep = (torch.rand(T, B, 1, generator=g) > 0.3).double()
    add = torch.randn(T, B, H, generator=g, dtype=torch.float64) * (1 - keep)
    valid = torch.rand(T, B, 1, generator=g) > 0.2
    hs_t = torch.rand(T, B, 1, generator=g, dtype=torch.float64) * 0.1
    weights = [torch.randn(*s, generator=g, dtype=torch.float64, requires_grad=True)
               for s in [(3 * H, H), (3 * H,), (H, H), (H,), (H, H), (H,)]]  # fmt: skip
    utils = ("test_schema", "test_autograd_registration", "test_faketensor")
    for args in [(xw, h0, keep, add, valid, 0.0, hs_t, 2, *weights),
                 (xw, h0, None, None, None, 0.1, None, 1, *weights)]:  # fmt: skip
        torch.library.opcheck(_scan_op, args, test_utils=utils)
        outs = _scan_op(*args)
        saved = (h0, outs[0], *outs[1:6], outs[6] if args[2] is not None else None,
                 args[2], args[4], args[6], weights[0], weights[2], weights[4])  # fmt: skip
        bargs = (args[7], args[5], args[3] is not None, torch.randn_like(outs[0]),
                 *(t.detach() if isinstance(t, torch.Tensor) else t for t in saved))  # fmt: skip
        torch.library.opcheck(_scan_backward_op, bargs, test_utils=("test_schema", "test_faketensor"))


def test_recurrent_mode_compiles_to_one_graph_without_recompiling():
    torch.manual_seed(0)
    module = GRUODEModule(I, H, in_key="x", out_key="h", dt_key="dt")

    def loss(x, dt, is_init, state):
        td = TensorDict({"x": x, "dt": dt, "is_init": is_init, "recurrent_state": state}, [B, T])
        with set_recurrent_mode(True):
            return module(td)["h"].pow(2).sum()

    compiled = torch.compile(loss, fullgraph=True)
    params = list(module.parameters())
    start = time.perf_counter()
    for seed in range(3):  # new values, same shapes: compiled once
        args = fresh(seed)
        got = compiled(*args)
        got_grads = torch.autograd.grad(got, params)
        if seed == 0:
            first = time.perf_counter() - start
            torch._dynamo.config.error_on_recompile = True
        ref = loss(*args)
        torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)
        for a, b in zip(got_grads, torch.autograd.grad(ref, params)):
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    torch._dynamo.config.error_on_recompile = False
    print(f"first compile (forward + backward): {first:.1f} s")


@pytest.fixture(autouse=True)
def _reset_dynamo():
    torch._dynamo.reset()
    yield
    torch._dynamo.config.error_on_recompile = False
    torch._dynamo.reset()


def test_sequential_mode_compiles_to_one_graph_without_recompiling():
    torch.manual_seed(0)
    module = GRUODEModule(I, H, num_layers=2, in_key="x", out_key="h", dt_key="dt")

    def step(x, is_init, state):
        dt = torch.full((B, 1), 0.1)
        td = TensorDict({"x": x, "dt": dt, "is_init": is_init, "recurrent_state": state}, [B])
        out = module(td)
        return out["h"], out["next", "recurrent_state"]

    compiled = torch.compile(step, fullgraph=True)
    x, _, is_init, _ = fresh(0)
    state = torch.zeros(B, 2, H)
    ref_state = state
    with torch.no_grad():
        for t in range(T):
            h, state = compiled(x[:, t], is_init[:, t], state)
            ref_h, ref_state = step(x[:, t], is_init[:, t], ref_state)
            torch.testing.assert_close(h, ref_h, atol=1e-6, rtol=1e-5)
            if t == 0:
                torch._dynamo.config.error_on_recompile = True
    torch.testing.assert_close(state, ref_state, atol=1e-6, rtol=1e-5)
