"""Array ops for the batch-1 collection fast path (:meth:`Core.acting_step`).

At batch size 1 a NumPy op on a 1 x 128 array costs well under a microsecond of
overhead against several for a torch op (dispatch), so on CPU the collection
policy runs its arithmetic in NumPy on views of the same memory (:class:`NumPyOps`);
elsewhere (GPUs, other dtypes) the same code runs on torch ops (:class:`TorchOps`).
A core's :meth:`~torchrl_gruode.cores.Core.acting_step` receives one of them as
``xp`` and writes its step once for both.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

__all__ = [
    "NumPyOps",
    "TorchOps",
    "gru_gate_step",
    "gru_gate_weights",
    "ops_for",
    "transposed_linear",
    "via_torch",
]


class TorchOps:
    """The few array ops a policy step needs, on torch tensors (any device).

    Examples:
        >>> import torch
        >>> TorchOps.relu(TorchOps.addmm(torch.zeros(2), torch.ones(1, 3), -torch.ones(3, 2)))
        tensor([[0., 0.]])
    """

    name = "torch"
    array = staticmethod(lambda t: t)
    tensor = staticmethod(lambda a: a)
    addmm = staticmethod(torch.addmm)
    cat = staticmethod(lambda xs: torch.cat(xs, -1))
    where = staticmethod(torch.where)
    sigmoid, tanh, relu = staticmethod(torch.sigmoid), staticmethod(torch.tanh), staticmethod(torch.relu)
    elu, softplus = staticmethod(nn.functional.elu), staticmethod(nn.functional.softplus)
    log, clamp_min = staticmethod(torch.log), staticmethod(torch.clamp_min)
    clamp = staticmethod(torch.clamp)


def _np_addmm(b, x, w):
    y = x @ w
    y += b
    return y


class NumPyOps:
    """The same ops in NumPy, for CPU tensors (tensors and arrays share memory both ways).

    Examples:
        >>> import numpy as np
        >>> NumPyOps.sigmoid(np.zeros(2))
        array([0.5, 0.5])
    """

    name = "numpy"
    array = staticmethod(lambda t: t.numpy())
    tensor = staticmethod(torch.from_numpy)
    addmm = staticmethod(_np_addmm)
    cat = staticmethod(lambda xs: np.concatenate(xs, -1))
    where = staticmethod(np.where)
    # 1 / (1 + e^-x) through tanh: the same function, without exp's overflow warnings
    sigmoid = staticmethod(lambda x: 0.5 * np.tanh(0.5 * x) + 0.5)
    tanh = staticmethod(np.tanh)
    relu = staticmethod(lambda x: np.maximum(x, 0))
    elu = staticmethod(lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0))))
    softplus = staticmethod(lambda x: np.logaddexp(0, x))
    log, clamp_min = staticmethod(np.log), staticmethod(np.maximum)
    clamp = staticmethod(lambda x, lo, hi: np.minimum(np.maximum(x, lo), hi))


def ops_for(t: Tensor):
    """NumPy for CPU float32/float64 tensors, torch otherwise (GPUs, other dtypes).

    Examples:
        >>> import torch
        >>> ops_for(torch.zeros(1)).name, ops_for(torch.zeros(1, dtype=torch.bfloat16)).name
        ('numpy', 'torch')
    """
    if t.device.type == "cpu" and t.dtype in (torch.float32, torch.float64):
        return NumPyOps
    return TorchOps


def via_torch(xp, fn, *arrays):
    """Apply a torch function (one the fast path does not inline) to ``xp`` arrays.

    Examples:
        >>> import numpy as np, torch
        >>> via_torch(NumPyOps, torch.neg, np.ones(2, dtype=np.float32))
        array([-1., -1.], dtype=float32)
    """
    with torch.no_grad():
        out = fn(*(xp.tensor(a) for a in arrays))
    return tuple(xp.array(o) for o in out) if isinstance(out, tuple) else xp.array(out)


def transposed_linear(lin: nn.Linear, prefix: str) -> dict[str, Tensor]:
    """``{prefix_w: W^T (contiguous), prefix_b: b}``, detached copies of a Linear's parameters.

    Examples:
        >>> from torch import nn
        >>> w = transposed_linear(nn.Linear(3, 2), "head")
        >>> w["head_w"].shape, w["head_b"].shape
        (torch.Size([3, 2]), torch.Size([2]))
    """
    # detached: a transposed view of a parameter still requires grad, even under no_grad
    return {f"{prefix}_w": lin.weight.detach().t().contiguous(), f"{prefix}_b": lin.bias.detach().clone()}


def gru_gate_weights(w_ih: Tensor, w_hh: Tensor, b_ih: Tensor, b_hh: Tensor) -> dict[str, Tensor]:
    """A GRU cell's weights packed so that one product of ``[x, h]`` gives every gate.

    Columns: ``[x-part + h-part of r, z | x-part of n | h-part of n]`` (n needs its
    h-part apart, scaled by r), zeros elsewhere. See :func:`gru_gate_step`.

    Examples:
        >>> from torch import nn
        >>> cell = nn.GRUCell(3, 4)
        >>> gru_gate_weights(cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh)["rnn_w"].shape
        torch.Size([7, 16])
    """
    w_ih, w_hh, b_ih, b_hh = (t.detach() for t in (w_ih, w_hh, b_ih, b_hh))
    H, n_in = w_hh.shape[1], w_ih.shape[1]
    w = w_ih.new_zeros(n_in + H, 4 * H)
    w[:n_in, : 3 * H] = w_ih.t()
    w[n_in:, : 2 * H] = w_hh[: 2 * H].t()
    w[n_in:, 3 * H :] = w_hh[2 * H :].t()
    b = torch.cat([b_ih[: 2 * H] + b_hh[: 2 * H], b_ih[2 * H :], b_hh[2 * H :]])
    return {"rnn_w": w, "rnn_b": b}


def gru_gate_step(xp, x, h, weights: dict):
    """One GRU cell step on ``xp`` arrays with :func:`gru_gate_weights`: ``n + z (h - n)``.

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> cell = nn.GRUCell(3, 4)
        >>> w = gru_gate_weights(cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh)
        >>> x, h = torch.randn(1, 3), torch.randn(1, 4)
        >>> torch.allclose(gru_gate_step(TorchOps, x, h, w), cell(x, h), atol=1e-6)
        True
    """
    g = xp.addmm(weights["rnn_b"], xp.cat([x, h]), weights["rnn_w"])
    H = h.shape[-1]
    rz = xp.sigmoid(g[:, : 2 * H])
    n_ = xp.tanh(g[:, 2 * H : 3 * H] + rz[:, :H] * g[:, 3 * H :])
    return n_ + rz[:, H:] * (h - n_)  # GRUCell: n + z (h - n)
