"""The fused GRU-ODE scan under ``torch.autocast`` (bf16 on the CPU), forward and backward.

Reference: the fp32 autograd loop (``fused=False``) without autocast. Tolerances:
bf16 keeps 8 significant bits, so rounding one operand costs a relative error of
at most ``2**-9``; a product of two rounded operands at most ``2**-8`` (0.4%). The
scan rounds only the operands of its matrix products (the state, its
accumulation and every elementwise step stay in fp32), and those errors are
independent from step to step and partly average out, so the measured errors of
outputs and gradients sit near ``2**-8`` (2e-3 to 4e-3 in relative norm at these
sizes). (The default runs the small per-step products in fp32 with the bf16-rounded
weights and only the weight-gradient products after the loop in bf16; the input
projections are bf16 under autocast either way.) The tests allow four times that, ``2**-6``; they also require an error of
at least ``2**-14``, a hundred times the fp32 scan's (about 1e-7), so a silent
fall-back to fp32 fails them.
"""

from __future__ import annotations

import pytest
import torch
from torch.func import functional_call, grad, vmap

from torchrl_gruode.modules import GRUODECell
from torchrl_gruode.modules import _gruode_scan as scan
from torchrl_gruode.modules._gruode_scan import gruode_euler_scan

LOW, HIGH = 2.0**-14, 2.0**-6  # allowed range of bf16's relative error (see above)


def sequence(B=6, T=12, I=5, H=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, T, I, generator=g)
    dt = 0.2 * torch.rand(B, T, 1, generator=g)
    is_init = torch.rand(B, T, 1, generator=g) < 0.25
    lengths = torch.randint(T // 2, T + 1, (B, 1), generator=g)
    valid = torch.arange(T).expand(B, T) < lengths  # padding after each slice's end
    h0 = torch.randn(B, H, generator=g)
    h_reset = torch.randn(B, T, H, generator=g)
    weight = torch.randn(B, T, H, generator=g)
    return x, dt, is_init, valid, h0, h_reset, weight


def relative_error(a, ref):
    return ((a.double() - ref.double()).norm() / ref.double().norm()).item()


def run(cell, data, *, fused, bf16, per_step_dt, resets):
    x, dt, is_init, valid, h0, h_reset, weight = data
    cell.fused = fused
    x, h0 = x.clone().requires_grad_(True), h0.clone().requires_grad_(True)
    kwargs = dict(h0=h0)
    if resets:
        kwargs.update(is_init=is_init, valid=valid, h_reset=h_reset)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        out = cell.forward_sequence(x, dt if per_step_dt else 0.1, **kwargs)
        loss = (out * weight).sum()
    grads = torch.autograd.grad(loss, [x, h0, *cell.parameters()])
    return out, grads


@pytest.mark.parametrize("steps", [1, 3])
@pytest.mark.parametrize("per_step_dt", [False, True])
@pytest.mark.parametrize("resets", [False, True])
@pytest.mark.parametrize("bf16_steps", [False, True])
def test_bf16_scan_matches_the_fp32_loop_within_bf16_rounding(
    steps, per_step_dt, resets, bf16_steps, monkeypatch
):
    """``bf16_steps``: the per-step products in bf16 too (else fp32 with bf16-rounded weights)."""
    monkeypatch.setattr(scan, "STEP_PRODUCTS_IN_LOW_PRECISION", bf16_steps)
    torch.manual_seed(steps)
    cell = GRUODECell(5, 16, steps=steps)
    data = sequence(seed=steps)
    opts = dict(per_step_dt=per_step_dt, resets=resets)
    out_ref, grads_ref = run(cell, data, fused=False, bf16=False, **opts)
    out, grads = run(cell, data, fused=True, bf16=True, **opts)
    # fp32 out, fp32 gradients of the fp32 master weights
    assert out.dtype == torch.float32
    assert all(g.dtype == torch.float32 for g in grads)
    names = ["x", "h0", *(n for n, _ in cell.named_parameters())]
    for name, a, ref in zip(["out", *names], [out, *grads], [out_ref, *grads_ref]):
        err = relative_error(a, ref)
        assert LOW < err < HIGH, f"{name}: relative error {err:.2e} not in ({LOW:.1e}, {HIGH:.1e})"


def test_fp32_scan_is_untouched_outside_autocast():
    cell = GRUODECell(5, 16, steps=3)
    data = sequence()
    out_ref, grads_ref = run(cell, data, fused=False, bf16=False, per_step_dt=True, resets=True)
    out, grads = run(cell, data, fused=True, bf16=False, per_step_dt=True, resets=True)
    torch.testing.assert_close(out, out_ref, atol=1e-5, rtol=1e-5)
    for a, ref in zip(grads, grads_ref):
        torch.testing.assert_close(a, ref, atol=1e-5, rtol=1e-5)


def test_bf16_no_grad_scan_equals_the_saving_scan():
    """Target and acting passes (nothing saved) compute what the training pass computes."""
    cell = GRUODECell(5, 16, steps=3)
    x, dt, is_init, valid, h0, h_reset, _ = sequence()
    kwargs = dict(h0=h0, is_init=is_init, valid=valid, h_reset=h_reset)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        saving = cell.forward_sequence(x, dt, **kwargs)
        assert saving.requires_grad
        with torch.no_grad():
            plain = cell.forward_sequence(x, dt, **kwargs)
    torch.testing.assert_close(plain, saving.detach(), atol=1e-6, rtol=1e-6)


class Scan(torch.nn.Module):
    """The scan alone under autocast (inputs projected outside, so that only the scan's
    own rounding is compared: autocast's ``linear`` under ``vmap`` rounds differently)."""

    def __init__(self):
        super().__init__()
        self.cell = GRUODECell(5, 16, steps=3)

    def forward(self, xw):
        cell = self.cell
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return gruode_euler_scan(
                xw, xw.new_zeros(xw.shape[1], 16), None, None, 0.1, 3,
                cell.gru_cell, cell.ode_func.lin1, cell.ode_func.lin2,
            )  # fmt: skip


def test_bf16_under_torch_func_grad_and_vmap_equals_eager():
    """The transform path (``_ScanBackward``, the vmap rule) under autocast."""
    model = Scan()
    xw = torch.randn(12, 6, 48)
    params = {k: v.detach() for k, v in model.named_parameters() if "_ih" not in k}

    def loss(p, xb):
        return functional_call(model, p, (xb,), strict=False).pow(2).sum()

    got = grad(loss)(params, xw)
    used = [v for k, v in model.named_parameters() if "_ih" not in k]  # the scan's weights
    ref = torch.autograd.grad(model(xw).pow(2).sum(), used)
    for (name, a), b in zip(got.items(), ref):
        assert a.dtype == torch.float32, name
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5, msg=name)
    # vmap over a batch of sequences folds into one scan: the same states per member
    batched = vmap(lambda xb: functional_call(model, params, (xb,), strict=False), in_dims=1, out_dims=1)(
        xw.view(12, 2, 3, 48)
    )
    torch.testing.assert_close(batched.reshape(12, 6, 16), model(xw), atol=1e-6, rtol=1e-6)


def test_bf16_scan_under_torch_compile_matches_the_fp32_loop():
    """The custom-operator path: its fake kernels must give the real dtypes (weight
    gradients in bf16, bias gradients in fp32), or the compiled backward reads garbage."""
    torch._dynamo.reset()
    cell = GRUODECell(5, 16, steps=1)
    x = sequence()[0]

    def loss(xb):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return (cell.forward_sequence(xb, 0.1) * 1.0).pow(2).sum()

    compiled = torch.compile(loss, fullgraph=True)
    got = torch.autograd.grad(compiled(x), list(cell.parameters()))
    cell.fused = False
    ref = torch.autograd.grad(cell.forward_sequence(x, 0.1).pow(2).sum(), list(cell.parameters()))
    for (name, _), a, b in zip(cell.named_parameters(), got, ref):
        assert a.dtype == torch.float32, name
        err = relative_error(a, b)
        assert LOW < err < HIGH, f"{name}: relative error {err:.2e} not in ({LOW:.1e}, {HIGH:.1e})"
