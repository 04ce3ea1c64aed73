"""A fused, hand-differentiated GRU-ODE scan (GRU cell + Euler ODE steps) over a sequence.

Written by hand because neither torch nor TorchRL has it: ``torch.nn.GRU`` has no
ODE between steps, and the autograd graph of a Python time loop (about 15 nodes per
step, each recording and replaying its own weight-gradient matmul) costs twice the
arithmetic. Here the forward loop keeps only the hidden-to-hidden matmuls, the
backward loop only the matmuls that carry the gradient to the previous hidden
state, and every weight gradient is one large matmul over all (time, batch) rows
after the loop.

The math is exactly :class:`~torchrl_gruode.modules.gruode.GRUODECell` with the default
:class:`~torchrl_gruode.modules.gruode.ODEFunc` (Linear-Tanh-Linear) and ``method="euler"``;
``tests/modules/test_gruode.py`` checks outputs and every gradient against the
plain autograd loop. Only the sequence path uses it; single steps use
``torch.nn.GRUCell``.

Transforms: :class:`GRUODEEulerScan` is a ``setup_context``-style function with a
``vmap`` rule (a batch over data folds into the scan's batch; a batch over weights,
as TorchRL's ensembles of critics, runs one scan per member), and its backward is
itself vmappable, so ``torch.func.grad``, ``vmap`` and ``vmap(grad)`` work. Under
``torch.compile`` the scan and its backward are two custom operators
(``torchrl_gruode::gruode_scan``, ``::gruode_scan_backward``): one opaque node in
the graph, so compile time does not grow with the sequence length.

Mixed precision: under ``torch.autocast`` (bf16 on the CPU) :func:`gruode_euler_scan`
hands the scan the recurrent weights in autocast's dtype and everything else (the
state, input projections, masks, step sizes) in the weights' own dtype: the
weight-gradient products after the loop run in bf16, the state and every
elementwise step in fp32, and the small per-step products in fp32 with the
bf16-rounded weights (:data:`STEP_PRODUCTS_IN_LOW_PRECISION` puts them in bf16
too). The gradients flow back to the fp32 master weights through the casts.
"""

from __future__ import annotations

import contextlib
import functools

import torch
from torch import Tensor

from torchrl_gruode.ode import Euler

_EULER = Euler()  # the Euler rule of ode.py, applied with the slope the scan computes


def _mm(a: Tensor, b: Tensor, dtype: torch.dtype | None = None) -> Tensor:
    """``a @ b`` in ``dtype`` (default ``b``'s): the lower-precision product of the
    mixed mode (bf16 weights, fp32 state), the plain one when the dtypes agree."""
    dtype = b.dtype if dtype is None else dtype
    if a.dtype == dtype and b.dtype == dtype:
        return torch.mm(a, b)
    return torch.mm(a.to(dtype), b.to(dtype))


def _addmm(c: Tensor, a: Tensor, w: Tensor, out: Tensor | None = None) -> Tensor:
    """``c + a @ w`` into ``out``: one ``addmm`` when all share a dtype; with
    lower-precision weights ``w`` the product runs in ``w``'s dtype and the sum in
    ``c``'s (the state's accumulation stays in its own precision)."""
    if a.dtype == w.dtype == c.dtype:
        return torch.addmm(c, a, w, out=out)
    prod = torch.mm(a.to(w.dtype), w)
    return torch.add(c, prod, out=out) if out is not None else torch.add(c, prod)


#: Whether the scan's per-step products (``[B, H] @ [H, 3H]`` and the ODE MLP's) run in
#: the low precision of mixed mode too. They are latency-bound (64 x 128 x 384 takes
#: about as long in bf16 as in fp32 on an AMX CPU) and the casts of the state each step
#: cost more than they save, so by default they run in the state's dtype with the
#: bf16-rounded weights, and only the large weight-gradient products after the loop
#: run in bf16.
STEP_PRODUCTS_IN_LOW_PRECISION = False


def _step_weight(w: Tensor, dtype: torch.dtype) -> Tensor:
    """The weight the per-step products use (see :data:`STEP_PRODUCTS_IN_LOW_PRECISION`)."""
    if STEP_PRODUCTS_IN_LOW_PRECISION or w.dtype == dtype:
        return w
    return w.to(dtype)


def _autocast_off(fn):
    """Run ``fn`` with autocast disabled: the scan picks its dtypes itself (the
    matmul operands' dtype is that of the weights it is given), and autocast has
    no rule for the ``out=`` variants it uses."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with contextlib.ExitStack() as stack:
            for device in _AUTOCAST_DEVICES:
                if torch.is_autocast_enabled(device):
                    stack.enter_context(torch.autocast(device, enabled=False))
            return fn(*args, **kwargs)

    return wrapper


_AUTOCAST_DEVICES = ("cpu", "cuda")


class GRUODEEulerScan(torch.autograd.Function):
    """Run ``T`` GRU-ODE steps; inputs time-major.

    Args (to :meth:`apply`):
        xw: input projections ``x @ W_ih^T + b_ih``, ``[T, B, 3H]``.
        h0: the state before the first step, ``[B, H]``.
        keep: ``[T, B, 1]`` float, 0 where the state is reset before the step
            (``is_init``), else 1; or ``None`` for no resets.
        add: ``[T, B, H]``, the state a reset starts from, zero where ``keep`` is 1
            (the state before step ``t`` is ``keep_t h_{t-1} + add_t``); or ``None``
            for resets to zero. Needs ``keep``.
        valid: ``[T, B, 1]`` bool, False on padded steps (the state is carried
            unchanged); or ``None``.
        hs: the Euler step size ``dt / steps``: a float or ``[T, B, 1]``.
        steps: number of Euler sub-steps per time step.
        w_hh, b_hh, w1, b1, w2, b2: the GRU hidden weights and the ODE MLP.

    Returns:
        ``out``, ``[T, B, H]``, the state after each step (after the ODE solve), then
        the intermediates the backward reads (non-differentiable outputs, so that
        ``torch.func`` transforms see a ``setup_context``-style function).

    Examples:
        >>> import torch
        >>> cell, l1, l2 = torch.nn.GRUCell(3, 4), torch.nn.Linear(4, 4), torch.nn.Linear(4, 4)
        >>> xw = torch.nn.functional.linear(torch.randn(5, 2, 3), cell.weight_ih, cell.bias_ih)
        >>> out = GRUODEEulerScan.apply(xw, torch.zeros(2, 4), None, None, None, 0.1, 1, cell.weight_hh,
        ...                             cell.bias_hh, l1.weight, l1.bias, l2.weight, l2.bias)[0]
        >>> out.shape
        torch.Size([5, 2, 4])
        >>> x0 = torch.linalg.lstsq(cell.weight_ih, (xw[0] - cell.bias_ih).T).solution.T
        >>> h1 = cell(x0, torch.zeros(2, 4))  # the first step by hand: GRU cell, one Euler step
        >>> torch.allclose(out[0], h1 + 0.1 * l2(torch.tanh(l1(h1))), atol=1e-5)
        True
    """

    @staticmethod
    def forward(xw, h0, keep, add, valid, hs, steps, w_hh, b_hh, w1, b1, w2, b2):
        return _scan_saving(xw, h0, keep, add, valid, hs, steps, w_hh, b_hh, w1, b1, w2, b2)

    @staticmethod
    def setup_context(ctx, inputs, output):
        xw, h0, keep, add, valid, hs, steps, w_hh, b_hh, w1, b1, w2, b2 = inputs
        out, gh_all, rz_all, n_all, ys, us, hp_all = output
        ctx.mark_non_differentiable(gh_all, rz_all, n_all, ys, us, hp_all)
        # their gradients (always zero) arrive as None rather than as zero-filled tensors:
        # ys and us alone are [T, steps, B, H] each, memset on every backward otherwise
        ctx.set_materialize_grads(False)
        scalar_h = not isinstance(hs, Tensor)
        ctx.steps = steps
        ctx.hs = hs if scalar_h else None
        ctx.grad_add = add is not None
        ctx.save_for_backward(
            h0, out, gh_all, rz_all, n_all, ys, us, hp_all if keep is not None else None,
            keep, valid, None if scalar_h else hs, w_hh, w1, w2,
        )  # fmt: skip

    @staticmethod
    def vmap(info, in_dims, xw, h0, keep, add, valid, hs, steps, w_hh, b_hh, w1, b1, w2, b2):
        """``torch.vmap`` rule: a batch over data folds into the scan's batch (one fused
        scan); a batch over weights (an ensemble) runs one scan per member."""
        data = (xw, h0, keep, add, valid, hs)
        weights = (w_hh, b_hh, w1, b1, w2, b2)
        d_dims, w_dims = in_dims[:6], in_dims[7:]
        N = info.batch_size
        if all(d is None for d in w_dims):
            # every data input gets the vmapped dim in front of its batch dim (dim 1 of
            # time-major [T, B, ...] tensors, dim 0 of h0), then the two are merged
            def fold(t, d, bdim):
                if t is None or not isinstance(t, Tensor):
                    return t
                t = t.unsqueeze(bdim).expand(*t.shape[:bdim], N, *t.shape[bdim:]) if d is None \
                    else t.movedim(d, bdim)
                return t.reshape(*t.shape[:bdim], -1, *t.shape[bdim + 2 :])

            if all(d is None for d in d_dims):  # nothing batched: the plain call
                outs = GRUODEEulerScan.apply(*data, steps, *weights)
                return outs, (None,) * len(outs)
            B = h0.shape[0] if d_dims[1] is None else h0.movedim(d_dims[1], 0).shape[1]
            folded = [fold(xw, d_dims[0], 1), fold(h0, d_dims[1], 0), fold(keep, d_dims[2], 1),
                      fold(add, d_dims[3], 1), fold(valid, d_dims[4], 1), fold(hs, d_dims[5], 1)]  # fmt: skip
            outs = GRUODEEulerScan.apply(*folded, steps, *weights)
            out, gh_all, rz_all, n_all, ys, us, hp_all = outs

            def unfold(t, bdim):
                return t.reshape(*t.shape[:bdim], N, B, *t.shape[bdim + 1 :])

            results = (unfold(out, 1), unfold(gh_all, 1), unfold(rz_all, 1), unfold(n_all, 1),
                       unfold(ys, 2), unfold(us, 2))  # fmt: skip
            if hp_all.numel():
                return (*results, unfold(hp_all, 1)), (1, 1, 1, 1, 2, 2, 1)
            return (*results, hp_all), (1, 1, 1, 1, 2, 2, None)
        # an ensemble of weights: one scan per member, stacked
        args = (xw, h0, keep, add, valid, hs, steps, w_hh, b_hh, w1, b1, w2, b2)

        def member(i):
            return [a if d is None or not isinstance(a, Tensor) else a.select(d, i)
                    for a, d in zip(args, in_dims)]  # fmt: skip

        per = [GRUODEEulerScan.apply(*member(i)) for i in range(N)]
        outs = tuple(torch.stack(list(o), 0) for o in zip(*per))
        return outs, (0,) * len(outs)

    @staticmethod
    def backward(ctx, grad_out, *_):
        # First order only (the hand-written steps record no graph). Under torch.func
        # transforms (vmap of grad) the backward is itself a function with a vmap rule.
        saved = ctx.saved_tensors
        if grad_out is None:  # (grads are not materialised) only the side outputs had one
            grad_out = torch.zeros_like(saved[1])
        if torch._C._are_functorch_transforms_active():
            grads = _ScanBackward.apply(ctx.steps, ctx.hs, ctx.grad_add, grad_out, *saved)
        else:
            with torch.no_grad():
                grads = _scan_backward(ctx.steps, ctx.hs, ctx.grad_add, grad_out, *saved)
        grad_xw, grad_h0, grad_add, *weight_grads = grads
        grad_add = grad_add if ctx.grad_add else None
        return (grad_xw, grad_h0, None, grad_add, None, None, None, *weight_grads)


class _ScanBackward(torch.autograd.Function):
    """:func:`_scan_backward` as a function ``torch.vmap`` can batch (one scan per member)."""

    @staticmethod
    def forward(steps, hs, grad_add, grad_out, *saved):
        with torch.no_grad():
            return _scan_backward(steps, hs, grad_add, grad_out, *saved)

    @staticmethod
    def setup_context(ctx, inputs, output):
        pass

    @staticmethod
    def vmap(info, in_dims, steps, hs, grad_add, grad_out, *saved):
        args = (grad_out, *saved)
        dims = in_dims[3:]
        per = []
        for i in range(info.batch_size):
            member = [a if d is None or a is None else a.select(d, i) for a, d in zip(args, dims)]
            per.append(_ScanBackward.apply(steps, hs, grad_add, *member))
        outs = tuple(torch.stack(list(o), 0) for o in zip(*per))
        return outs, (0,) * len(outs)


@_autocast_off
def _scan_backward(steps, hs, grad_add, grad_out, *saved):
    """The backward of :class:`GRUODEEulerScan` (see the module docstring): the gradients
    of ``xw, h0, add, w_hh, b_hh, w1, b1, w2, b2`` (that of ``add`` empty unless
    ``grad_add``)."""
    (h0, out, gh_all, rz_all, n_all, ys, us, hp_all, keep, valid, hs_t, w_hh, w1, w2) = saved
    scalar_h = hs_t is None
    T, B, H = out.shape
    if hp_all is None:  # no resets: the previous state is the previous output
        hp_all = torch.cat([h0.unsqueeze(0), out[:-1]], 0)
    r_all, z_all = rz_all[..., :H], rz_all[..., H:]
    # Local derivative factors, one batched pass each before the loop, laid out so
    # that two products per step give [dL/dhp (direct) | dL/da_z] and
    # [dL/da_r | dL/dgh_n]: with the gates reordered (z, r, n) these sit side by
    # side in one row, and the step's matmul reads dgh = work[:, H:] directly.
    f1 = out.new_empty(T, B, 2, H)  # [z | (hp - n) z (1 - z)]
    f2 = out.new_empty(T, B, 2, H)  # [gh_n r (1 - r) | r]
    omz = 1 - z_all
    f1[:, :, 0] = z_all
    torch.mul(torch.sub(hp_all, n_all), z_all, out=f1[:, :, 1]).mul_(omz)
    torch.mul(r_all, 1 - r_all, out=f2[:, :, 0]).mul_(gh_all[..., 2 * H :])
    f2[:, :, 1] = r_all
    c_n = torch.addcmul(omz, omz, n_all * n_all, value=-1)  # (1 - z)(1 - n^2)
    c_u = torch.addcmul(torch.ones((), dtype=us.dtype, device=us.device), us, us, value=-1)
    work = out.new_empty(T, B, 4 * H)  # [dhp direct | dgh_z | dgh_r | dgh_n] per step
    dn_all = out.new_empty(T, B, H)
    dys = out.new_empty(T, steps, B, H)  # dL/dy after each Euler step
    dpre = torch.empty_like(us)
    sw_hh, sw1, sw2 = (_step_weight(w, out.dtype) for w in (w_hh, w1, w2))
    w_hh_zrn = torch.cat([sw_hh[H : 2 * H], sw_hh[:H], sw_hh[2 * H :]], 0)
    w2s = sw2 * hs if scalar_h else None  # fold a scalar step size into W2
    go_l = grad_out.unbind(0) if grad_out is not None else None
    f1_l, f2_l, c_n_l, c_u_l = f1.unbind(0), f2.unbind(0), c_n.unbind(0), c_u.unbind(0)
    work_l, dn_l, dys_l, dpre_l = work.unbind(0), dn_all.unbind(0), dys.unbind(0), dpre.unbind(0)
    keep_l = keep.unbind(0) if keep is not None else None
    valid_l = valid.unbind(0) if valid is not None else None
    hs_l = None if scalar_h else hs_t.unbind(0)
    grad_add_all = out.new_empty(T, B, H) if grad_add else out.new_empty(0)
    ga_l = grad_add_all.unbind(0) if grad_add else None
    g = torch.zeros_like(h0)
    for t in range(T - 1, -1, -1):
        dy_t, dpre_t, c_u_t = dys_l[t], dpre_l[t], c_u_l[t]
        last = dy_t[steps - 1]
        if go_l is not None:
            g = torch.add(g, go_l[t], out=last if valid is None else None)
        if valid is not None:
            gy = torch.mul(g, valid_l[t], out=last)
            g_skip = g - gy
        else:
            gy = g if go_l is not None else last.copy_(g)
        for k in range(steps - 1, -1, -1):
            if scalar_h:
                du = _mm(gy, w2s)
            else:
                du = _mm(torch.mul(gy, hs_l[t]), sw2)
            dp = torch.mul(du, c_u_t[k], out=dpre_t[k])
            gy = _addmm(gy, dp, sw1, out=dy_t[k - 1] if k > 0 else None)
        w_t = work_l[t]
        dn = torch.mul(gy, c_n_l[t], out=dn_l[t])
        torch.mul(gy.unsqueeze(1), f1_l[t], out=w_t[:, : 2 * H].view(B, 2, H))
        torch.mul(dn.unsqueeze(1), f2_l[t], out=w_t[:, 2 * H :].view(B, 2, H))
        g = _addmm(w_t[:, :H], w_t[:, H:], w_hh_zrn)
        if grad_add:
            ga_l[t].copy_(g)  # hp_t = keep_t h_{t-1} + add_t
        if keep is not None:
            g = g * keep_l[t]
        if valid is not None:
            g = g + g_skip
    grad_h0 = g
    dgh_zrn = work.view(T * B, 4 * H)[:, H:]
    gw = _mm(dgh_zrn.t(), hp_all.reshape(T * B, H), w_hh.dtype)
    gb = dgh_zrn.sum(0)
    grad_w_hh = torch.cat([gw[H : 2 * H], gw[:H], gw[2 * H :]], 0)
    grad_b_hh = torch.cat([gb[H : 2 * H], gb[:H], gb[2 * H :]], 0)
    dpre_flat = dpre.reshape(-1, dpre.shape[-1])
    grad_w1 = _mm(dpre_flat.t(), ys.reshape(-1, H), w1.dtype)
    grad_b1 = dpre_flat.sum(0)
    if scalar_h:
        da_flat = dys.reshape(-1, H)
        grad_w2 = _mm(da_flat.t(), us.reshape(-1, us.shape[-1]), w2.dtype).mul_(hs)
        grad_b2 = da_flat.sum(0).mul_(hs)
    else:
        da_flat = (dys * hs_t.unsqueeze(1)).reshape(-1, H)
        grad_w2 = _mm(da_flat.t(), us.reshape(-1, us.shape[-1]), w2.dtype)
        grad_b2 = da_flat.sum(0)
    # the input projections' gradient: [dL/da_r | dL/da_z | dL/da_n] in GRU order
    grad_xw = torch.cat([work[..., 2 * H : 3 * H], work[..., H : 2 * H], dn_all], -1)
    return (
        grad_xw, grad_h0, grad_add_all, grad_w_hh, grad_b_hh, grad_w1, grad_b1, grad_w2, grad_b2,
    )  # fmt: skip



@_autocast_off
def _scan_forward(xw, h0, keep, add, valid, hs, steps, w_hh, b_hh, w1, b1, w2, b2, *, save):
    """The forward of :class:`GRUODEEulerScan`, written once for both uses.

    ``save=True``: every intermediate goes to its own slot of a ``[T, ...]`` buffer
    for the backward; returns ``(out, gh_all, rz_all, n_all, ys, us, hp_all)``
    (``hp_all``, the state after the resets, is empty when there are no resets: it
    is then ``out`` shifted). ``save=False`` (target and acting passes): the same
    loop writes them into one small workspace reused every step (it stays in
    cache); returns ``out`` only.

    Each step is the GRU update (gates from ``xw`` and ``hp @ W_hh^T``), then
    ``steps`` sub-steps of :meth:`Euler.update <torchrl_gruode.ode.Euler.update>`
    with the slope of the ODE MLP.
    """
    T, B, H3 = xw.shape
    H = H3 // 3
    Hh = w1.shape[0]
    nT, nK = (T, steps) if save else (1, 1)
    out = xw.new_empty(T, B, H)
    gh_all = xw.new_empty(nT, B, H3)
    rz_all = xw.new_empty(nT, B, 2 * H)
    n_all = xw.new_empty(nT, B, H)
    ys = xw.new_empty(nT, nK, B, H)  # the input of each Euler step
    us = xw.new_empty(nT, nK, B, Hh)  # tanh(W1 y + b1) of each Euler step
    hp_all = xw.new_empty(nT, B, H) if keep is not None else xw.new_empty(0)
    f = xw.new_empty(B, H)  # the slope; also the last sub-step's result when padding may apply
    w_hh_t, w1_t, w2_t = (_step_weight(w, xw.dtype).t() for w in (w_hh, w1, w2))
    scalar_h = not isinstance(hs, Tensor)

    # Views unbound once: indexing inside the loop costs more than the small ops. Without
    # saving, every step's view is the one workspace.
    def per_step(buf):
        views = buf.unbind(0)
        return views if save else views * T

    x_rz, x_n = xw[..., : 2 * H].unbind(0), xw[..., 2 * H :].unbind(0)
    gh_l = per_step(gh_all)
    gh_rz, gh_n = per_step(gh_all[..., : 2 * H]), per_step(gh_all[..., 2 * H :])
    rz_l, r_l, z_l = per_step(rz_all), per_step(rz_all[..., :H]), per_step(rz_all[..., H:])
    n_l, out_l = per_step(n_all), out.unbind(0)
    if save:  # [t][k]: the input of Euler sub-step k of step t, and its tanh(W1 y + b1)
        ys_l, us_l = [y.unbind(0) for y in ys.unbind(0)], [u.unbind(0) for u in us.unbind(0)]
    else:
        ys_l = [ys[0, 0:1].expand(steps, B, H).unbind(0)] * T
        us_l = [us[0, 0:1].expand(steps, B, Hh).unbind(0)] * T
    hp_l = per_step(hp_all) if keep is not None else None
    keep_l = keep.unbind(0) if keep is not None else None
    add_l = add.unbind(0) if add is not None else None
    valid_l = valid.unbind(0) if valid is not None else None
    hs_l = [hs] * T if scalar_h else hs.unbind(0)
    h = h0
    for t in range(T):
        hp = h if keep is None else torch.mul(h, keep_l[t], out=hp_l[t])
        if add is not None:
            hp.add_(add_l[t])
        _addmm(b_hh, hp, w_hh_t, out=gh_l[t])
        torch.add(x_rz[t], gh_rz[t], out=rz_l[t]).sigmoid_()
        n = torch.addcmul(x_n[t], r_l[t], gh_n[t], out=n_l[t]).tanh_()
        yt, ut, h_t = ys_l[t], us_l[t], hs_l[t]
        y = torch.lerp(n, hp, z_l[t], out=yt[0])
        for k in range(steps):
            u = _addmm(b1, y, w1_t, out=ut[k]).tanh_()
            _addmm(b2, u, w2_t, out=f)
            if k < steps - 1:
                dest = yt[k + 1]
            else:  # the last sub-step writes the output, unless padding may overrule it
                dest = out_l[t] if valid is None else f
            y = _EULER.update(y, h_t, f, out=dest)
        if valid is not None:
            y = torch.where(valid_l[t], y, h, out=out_l[t])
        h = y
    if save:
        return out, gh_all, rz_all, n_all, ys, us, hp_all
    return out


def _scan_saving(xw, h0, keep, add, valid, hs, steps, w_hh, b_hh, w1, b1, w2, b2):
    """:func:`_scan_forward` keeping what the backward reads."""
    args = (xw, h0, keep, add, valid, hs, steps, w_hh, b_hh, w1, b1, w2, b2)
    return _scan_forward(*args, save=True)


def _scan_no_grad(xw, h0, keep, add, valid, hs, steps, w_hh, b_hh, w1, b1, w2, b2):
    """:func:`_scan_forward` keeping nothing for a backward pass (only the states)."""
    args = (xw, h0, keep, add, valid, hs, steps, w_hh, b_hh, w1, b1, w2, b2)
    return _scan_forward(*args, save=False)


# ---------------------------------------------------------------- torch.compile
# The same scan as two custom operators: torch.compile treats each as one opaque
# node (a graph with no per-step ops: it compiles in seconds, without graph breaks),
# with the hand-written backward registered as its gradient.

_Opt = Tensor | None


@torch.library.custom_op("torchrl_gruode::gruode_scan", mutates_args=())
def _scan_op(
    xw: Tensor, h0: Tensor, keep: _Opt, add: _Opt, valid: _Opt, hs: float, hs_t: _Opt,
    steps: int, w_hh: Tensor, b_hh: Tensor, w1: Tensor, b1: Tensor, w2: Tensor, b2: Tensor,
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:  # fmt: skip
    h = hs if hs_t is None else hs_t
    return _scan_saving(xw, h0, keep, add, valid, h, steps, w_hh, b_hh, w1, b1, w2, b2)


@_scan_op.register_fake
def _(xw, h0, keep, add, valid, hs, hs_t, steps, w_hh, b_hh, w1, b1, w2, b2):
    T, B, H3 = xw.shape
    H, Hh = H3 // 3, w1.shape[0]
    return (
        xw.new_empty(T, B, H), xw.new_empty(T, B, H3), xw.new_empty(T, B, 2 * H),
        xw.new_empty(T, B, H), xw.new_empty(T, steps, B, H), xw.new_empty(T, steps, B, Hh),
        xw.new_empty(T, B, H) if keep is not None else xw.new_empty(0),
    )  # fmt: skip


@torch.library.custom_op("torchrl_gruode::gruode_scan_backward", mutates_args=())
def _scan_backward_op(
    steps: int, hs: float, grad_add: bool, grad_out: Tensor, h0: Tensor, out: Tensor,
    gh_all: Tensor, rz_all: Tensor, n_all: Tensor, ys: Tensor, us: Tensor, hp_all: _Opt,
    keep: _Opt, valid: _Opt, hs_t: _Opt, w_hh: Tensor, w1: Tensor, w2: Tensor,
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:  # fmt: skip
    saved = (h0, out, gh_all, rz_all, n_all, ys, us, hp_all, keep, valid, hs_t, w_hh, w1, w2)
    with torch.no_grad():
        return _scan_backward(steps, hs, grad_add, grad_out.contiguous(), *saved)


@_scan_backward_op.register_fake
def _(steps, hs, grad_add, grad_out, h0, out, gh_all, rz_all, n_all, ys, us, hp_all, keep,
      valid, hs_t, w_hh, w1, w2):  # fmt: skip
    T, B, H = out.shape
    Hh = w1.shape[0]
    return (
        out.new_empty(T, B, 3 * H), torch.empty_like(h0),
        out.new_empty(T, B, H) if grad_add else out.new_empty(0),
        torch.empty_like(w_hh), out.new_empty(3 * H), torch.empty_like(w1), out.new_empty(Hh),
        torch.empty_like(w2), out.new_empty(H),
    )  # fmt: skip  (weight gradients in the weights' dtype, bias sums in the state's)


def _scan_op_setup_context(ctx, inputs, output):
    xw, h0, keep, add, valid, hs, hs_t, steps, w_hh, b_hh, w1, b1, w2, b2 = inputs
    out, gh_all, rz_all, n_all, ys, us, hp_all = output
    ctx.steps, ctx.hs, ctx.grad_add = steps, hs, add is not None
    ctx.save_for_backward(
        h0, out, gh_all, rz_all, n_all, ys, us, hp_all if keep is not None else None,
        keep, valid, hs_t, w_hh, w1, w2,
    )  # fmt: skip


def _scan_op_backward(ctx, grad_out, *_):
    saved = ctx.saved_tensors
    grad_xw, grad_h0, grad_add, *weight_grads = _scan_backward_op(
        ctx.steps, ctx.hs, ctx.grad_add, grad_out, *saved
    )
    grad_add = grad_add if ctx.grad_add else None
    return (grad_xw, grad_h0, None, grad_add, None, None, None, None, *weight_grads)


_scan_op.register_autograd(_scan_op_backward, setup_context=_scan_op_setup_context)


def gruode_euler_scan(
    xw: Tensor,
    h0: Tensor,
    keep: Tensor | None,
    valid: Tensor | None,
    hs: float | Tensor,
    steps: int,
    gru_cell: torch.nn.GRUCell,
    lin1: torch.nn.Linear,
    lin2: torch.nn.Linear,
    add: Tensor | None = None,
) -> Tensor:
    """Functional entry point of :class:`GRUODEEulerScan` taking the modules' weights.

    Under ``torch.autocast`` (bf16 on the CPU) the recurrent products and the weight
    gradients run in autocast's dtype while the state, its accumulation and the
    returned states stay in the weights' dtype (fp32).

    Examples:
        >>> import torch
        >>> cell, l1, l2 = torch.nn.GRUCell(3, 4), torch.nn.Linear(4, 4), torch.nn.Linear(4, 4)
        >>> xw = torch.nn.functional.linear(torch.randn(5, 2, 3), cell.weight_ih, cell.bias_ih)
        >>> gruode_euler_scan(xw, torch.zeros(2, 4), None, None, 0.1, 1, cell, l1, l2).shape
        torch.Size([5, 2, 4])
        >>> with torch.autocast("cpu", dtype=torch.bfloat16):
        ...     low = gruode_euler_scan(xw.bfloat16(), torch.zeros(2, 4), None, None, 0.1, 1,
        ...                             cell, l1, l2)
        >>> low.dtype
        torch.float32
    """
    w_hh, b_hh = gru_cell.weight_hh, gru_cell.bias_hh
    if b_hh is None:  # bias=False: the same scan with zero biases
        b_hh = w_hh.new_zeros(w_hh.shape[0])
    w1, b1, w2, b2 = lin1.weight, lin1.bias, lin2.weight, lin2.bias
    device = xw.device.type
    if device in _AUTOCAST_DEVICES and torch.is_autocast_enabled(device):
        # mixed precision: the matrix products in autocast's dtype (the weights cast,
        # their gradients flow back to the fp32 masters), the state, its inputs and
        # every elementwise step in the weights' own dtype
        low, dtype = torch.get_autocast_dtype(device), w_hh.dtype
        xw, h0 = xw.to(dtype), h0.to(dtype)
        keep = keep if keep is None else keep.to(dtype)
        add = add if add is None else add.to(dtype)
        hs = hs.to(dtype) if isinstance(hs, Tensor) else hs
        if low != dtype:
            w_hh, w1, w2 = w_hh.to(low), w1.to(low), w2.to(low)
    weights = (w_hh, b_hh, w1, b1, w2, b2)
    if torch.compiler.is_compiling():  # one opaque node for the compiler (see above)
        hs_f, hs_t = (0.0, hs) if isinstance(hs, Tensor) else (float(hs), None)
        return _scan_op(xw, h0, keep, add, valid, hs_f, hs_t, steps, *weights)[0]
    transformed = torch._C._are_functorch_transforms_active()
    needs_grad = torch.is_grad_enabled() and any(
        isinstance(t, Tensor) and t.requires_grad for t in (xw, h0, hs, add, *weights)
    )
    if not (needs_grad or transformed):  # target and acting passes: nothing to save
        return _scan_no_grad(xw, h0, keep, add, valid, hs, steps, *weights)
    return GRUODEEulerScan.apply(xw, h0, keep, add, valid, hs, steps, *weights)[0]
