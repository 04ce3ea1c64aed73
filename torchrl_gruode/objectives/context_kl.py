"""The context regulariser ``K = sum_t KL(q(z_t | tau_:t) || p(z_t))`` (paper Eq. 7-8)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives import LossModule

from torchrl_gruode import keys
from torchrl_gruode.argcheck import check, non_negative_float

__all__ = ["ContextKLLoss", "gaussian_kl"]


def gaussian_kl(loc_q: Tensor, scale_q: Tensor, loc_p: Tensor, scale_p: Tensor) -> Tensor:
    """KL(N(loc_q, scale_q) || N(loc_p, scale_p)) of diagonal Gaussians, summed over the last dim.

    The closed form of the paper's Eq. 8:
    ``log(s_p / s_q) + (s_q**2 + (m_q - m_p)**2) / (2 s_p**2) - 1/2`` per dimension.

    Examples:
        >>> import torch
        >>> gaussian_kl(torch.zeros(3), torch.ones(3), torch.zeros(3), torch.ones(3))
        tensor(0.)
        >>> round(gaussian_kl(torch.ones(1), torch.ones(1), torch.zeros(1), torch.ones(1)).item(), 4)
        0.5
    """
    var_ratio = (scale_q / scale_p).pow(2)
    mean_term = ((loc_q - loc_p) / scale_p).pow(2)
    return 0.5 * (var_ratio + mean_term - 1.0 - var_ratio.log()).sum(-1)


class ContextKLLoss(LossModule):
    """KL between consecutive Gaussian contexts of one encoder, as a TorchRL loss.

    For a batch of sequences (time = the last batch dim) with contexts
    ``q_t = N(loc_t, scale_t)``, the prior of step ``t`` is

    * ``prior="previous"`` (default, the paper): the previous step's posterior
      ``q_{t-1}``, and ``N(0, I)`` at the first step of a sequence and at every
      ``is_init`` (an episode or slice start);
    * ``prior="standard"``: ``N(0, I)`` at every step (the public code's default).

    The per-step KL is summed over context dims. ``reduction="sum"`` (default,
    Eq. 7) sums it over the valid time steps of each sequence and averages over
    sequences; ``reduction="mean"`` averages over valid steps. Steps where the
    mask (``("collector", "mask")`` by default) is False do not count. The output
    ``loss_kl_context`` is ``weight`` times that value (lambda = 0.5 in the
    paper); ``kl_context`` is the unweighted value, detached, for logging.

    Keyword Args:
        weight: the balance weight lambda, a finite number >= 0.
        prior: ``"previous"`` or ``"standard"``.
        reduction: ``"sum"`` or ``"mean"`` over time, see above.
        detach_prior: stop gradients through the previous posterior used as prior.

    Keys (``loss.set_keys(...)``): ``loc``, ``scale``, ``is_init``, ``mask``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({
        ...     "context_loc": torch.zeros(4, 10, 3),
        ...     "context_scale": torch.ones(4, 10, 3),
        ...     "is_init": torch.zeros(4, 10, 1, dtype=torch.bool),
        ... }, batch_size=[4, 10])
        >>> loss = ContextKLLoss(weight=0.5)
        >>> loss(td)["loss_kl_context"]
        tensor(0.)
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable keys of :class:`ContextKLLoss`.

        Attributes:
            loc: the context's mean, ``[..., T, C]``.
            scale: the context's standard deviation, ``[..., T, C]``.
            is_init: episode (or slice) starts, ``[..., T, 1]``.
            mask: valid (not padded) steps, ``[..., T]``; used when present.
        """

        loc: NestedKey = keys.CONTEXT_LOC
        scale: NestedKey = keys.CONTEXT_SCALE
        is_init: NestedKey = keys.IS_INIT
        mask: NestedKey = keys.MASK

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_kl_context", "kl_context"]

    def __init__(
        self,
        *,
        weight: float = 0.5,
        prior: Literal["previous", "standard"] = "previous",
        reduction: Literal["sum", "mean"] = "sum",
        detach_prior: bool = False,
    ):
        weight = non_negative_float(weight, "weight")
        check(detach_prior, "detach_prior", "a bool", isinstance(detach_prior, bool))
        super().__init__()
        if prior not in ("previous", "standard"):
            raise ValueError(f"prior must be 'previous' or 'standard', got prior={prior!r}")
        if reduction not in ("sum", "mean"):
            raise ValueError(f"reduction must be 'sum' or 'mean', got reduction={reduction!r}")
        self.weight = weight
        self.prior = prior
        self.reduction = reduction
        self.detach_prior = detach_prior

    @property
    def in_keys(self):
        """The keys the loss reads: the context's loc and scale, ``is_init`` and the mask
        (the last two used when present)."""
        k = self.tensor_keys
        return [k.loc, k.scale, k.is_init, k.mask]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def kl_per_step(self, tensordict: TensorDictBase) -> Tensor:
        """The KL of every step, ``[..., T]`` (before masking and reduction).

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> td = TensorDict({
            ...     "context_loc": torch.tensor([[[1.0], [1.0]]]),
            ...     "context_scale": torch.ones(1, 2, 1),
            ...     "is_init": torch.tensor([[[True], [False]]]),
            ... }, batch_size=[1, 2])
            >>> ContextKLLoss().kl_per_step(td)  # N(1,1) vs N(0,1), then vs N(1,1)
            tensor([[0.5000, 0.0000]])
        """
        k = self.tensor_keys
        if tensordict.ndim == 0:
            raise ValueError(
                "ContextKLLoss needs a tensordict whose last batch dim is time; got batch_size=[]"
            )
        loc = tensordict.get(k.loc)
        scale = tensordict.get(k.scale)
        if loc.shape != scale.shape:
            raise ValueError(
                f"ContextKLLoss: loc and scale shapes differ: {tuple(loc.shape)} vs "
                f"{tuple(scale.shape)}"
            )
        zeros, ones = torch.zeros_like(loc), torch.ones_like(scale)
        if self.prior == "standard":
            return gaussian_kl(loc, scale, zeros, ones)
        prev_loc = torch.cat([zeros[..., :1, :], loc[..., :-1, :]], -2)
        prev_scale = torch.cat([ones[..., :1, :], scale[..., :-1, :]], -2)
        if self.detach_prior:
            prev_loc, prev_scale = prev_loc.detach(), prev_scale.detach()
        is_init = tensordict.get(k.is_init, None)
        if is_init is not None:
            is_init = is_init.reshape(loc.shape[:-1] + (1,))
            prev_loc = torch.where(is_init, zeros, prev_loc)
            prev_scale = torch.where(is_init, ones, prev_scale)
        return gaussian_kl(loc, scale, prev_loc, prev_scale)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        kl = self.kl_per_step(tensordict)
        mask = tensordict.get(self.tensor_keys.mask, None)
        if mask is not None:
            mask = mask.reshape(kl.shape)
            kl = torch.where(mask, kl, torch.zeros_like(kl))
        if self.reduction == "sum":
            value = kl.sum(-1).mean()
        elif mask is not None:
            value = kl.sum() / mask.sum().clamp_min(1)
        else:
            value = kl.mean()
        return TensorDict(
            {"loss_kl_context": self.weight * value, "kl_context": value.detach()},
            batch_size=[],
        )
