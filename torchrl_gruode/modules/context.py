"""The Gaussian context ``z_t = N(loc_t, scale_t)`` and how actor and critic read it.

The head maps the recurrent state ``h_t`` to the parameters of a diagonal
Gaussian (paper Eq. 3, ``z_t = o(h_t)``). Downstream networks read the context
through one of three feature maps:

* ``"params"`` (default, as the paper): ``concat(loc, log(scale**2))``, the mean
  and the log-variance, as the paper's public code feeds them;
* ``"mean"``: ``loc`` only;
* ``"sample"``: a reparameterised sample ``loc + scale * eps``;
* ``"hidden"``: the recurrent state ``h_t`` itself, as pomdp-baselines' recurrent
  baselines (RMF) read it; the Gaussian is still computed (for the KL term) but
  actor and critic do not read it.
"""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor, nn

from torchrl_gruode import keys

__all__ = ["CONTEXT_FEATURES", "GaussianContextHead", "context_features", "ContextModule"]

CONTEXT_FEATURES = ("params", "mean", "sample", "hidden")
"""The ways actor and critic can read a context, see :func:`context_features`."""

ContextFeatures = Literal["params", "mean", "sample", "hidden"]


def check_features(features: str) -> str:
    """Validate a context feature mode (a member of :data:`CONTEXT_FEATURES`).

    Examples:
        >>> check_features("mean")
        'mean'
        >>> check_features("logits")
        Traceback (most recent call last):
        ...
        ValueError: unknown context features='logits'; choose one of ('params', 'mean', 'sample', 'hidden')
    """
    if features not in CONTEXT_FEATURES:
        raise ValueError(
            f"unknown context features={features!r}; choose one of {CONTEXT_FEATURES}"
        )
    return features


def feature_size(context_size: int, features: str, hidden_size: int | None = None) -> int:
    """Width of the feature vector for a context of ``context_size`` dims (``"hidden"``: ``hidden_size``).

    Examples:
        >>> feature_size(8, "params"), feature_size(8, "mean"), feature_size(8, "hidden", 32)
        (16, 8, 32)
    """
    features = check_features(features)
    if features == "hidden":
        if hidden_size is None:
            raise ValueError("features='hidden' reads the recurrent state: pass hidden_size")
        return int(hidden_size)
    return 2 * context_size if features == "params" else context_size


def context_features(loc: Tensor, scale: Tensor, features: str = "params", hidden: Tensor | None = None) -> Tensor:
    """The vector that actor or critic reads from a context ``N(loc, scale)`` (or ``hidden``, ``h_t``).

    Examples:
        >>> import torch
        >>> loc, scale = torch.zeros(2, 3), torch.ones(2, 3)
        >>> context_features(loc, scale).shape  # mean and log-variance
        torch.Size([2, 6])
        >>> context_features(loc, scale, "mean").shape
        torch.Size([2, 3])
        >>> context_features(loc, scale, "hidden", hidden=torch.ones(2, 5)).shape
        torch.Size([2, 5])
    """
    check_features(features)
    if features == "hidden":
        if hidden is None:
            raise ValueError("features='hidden' reads the recurrent state: pass hidden=h")
        return hidden
    if features == "params":
        return torch.cat([loc, 2.0 * scale.log()], -1)
    if features == "mean":
        return loc
    return loc + scale * torch.randn_like(scale)


class GaussianContextHead(nn.Module):
    """``h -> (loc, scale)``: a linear layer and a positive scale map.

    The scale goes through TensorDict's :class:`~tensordict.nn.NormalParamExtractor`
    (a biased softplus with a lower bound), so it is always positive and the KL
    between consecutive contexts stays finite.

    Args:
        hidden_size: features of the recurrent state.
        context_size: dimensions of the Gaussian context.

    Keyword Args:
        scale_mapping: the positive map of the raw scale (see
            :class:`~tensordict.nn.NormalParamExtractor`).
        scale_lb: lower bound of the scale.

    Examples:
        >>> import torch
        >>> head = GaussianContextHead(16, 4)
        >>> loc, scale = head(torch.randn(5, 16))
        >>> loc.shape, bool((scale > 0).all())
        (torch.Size([5, 4]), True)
    """

    def __init__(
        self,
        hidden_size: int,
        context_size: int,
        *,
        scale_mapping: str = "biased_softplus_1.0",
        scale_lb: float = 1e-4,
    ):
        super().__init__()
        self.hidden_size = hidden_size
        self.context_size = context_size
        self.linear = nn.Linear(hidden_size, 2 * context_size)
        self.extract = NormalParamExtractor(scale_mapping=scale_mapping, scale_lb=scale_lb)

    def forward(self, h: Tensor) -> tuple[Tensor, Tensor]:
        return self.extract(self.linear(h))


class ContextModule(TensorDictModuleBase):
    """TensorDict side of the context: reads a state, writes loc, scale and features.

    Args:
        hidden_size: features of ``in_key``.
        context_size: dimensions of the context.

    Keyword Args:
        in_key: the recurrent output (``h_t``).
        loc_key, scale_key: where the Gaussian's parameters go (the
            :class:`~torchrl_gruode.objectives.ContextKLLoss` reads them).
        out_key: where the features for actor or critic go.
        features: ``"params"``, ``"mean"`` or ``"sample"``, see :func:`context_features`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> ctx = ContextModule(16, 4, in_key="h", out_key="context")
        >>> td = ctx(TensorDict({"h": torch.randn(3, 16)}, batch_size=[3]))
        >>> td["context"].shape, td["context_loc"].shape
        (torch.Size([3, 8]), torch.Size([3, 4]))
    """

    def __init__(
        self,
        hidden_size: int,
        context_size: int,
        *,
        in_key: NestedKey = "hidden",
        loc_key: NestedKey = keys.CONTEXT_LOC,
        scale_key: NestedKey = keys.CONTEXT_SCALE,
        out_key: NestedKey = keys.CONTEXT,
        features: ContextFeatures = "params",
    ):
        super().__init__()
        self.features = check_features(features)
        self.head = GaussianContextHead(hidden_size, context_size)
        self.in_keys = [in_key]
        self.out_keys = [loc_key, scale_key, out_key]

    @property
    def out_features(self) -> int:
        """Width of the features written under the context key."""
        return feature_size(self.head.context_size, self.features, self.head.hidden_size)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        h = tensordict.get(self.in_keys[0])
        loc, scale = self.head(h)
        tensordict.set(self.out_keys[0], loc)
        tensordict.set(self.out_keys[1], scale)
        tensordict.set(self.out_keys[2], context_features(loc, scale, self.features, h))
        return tensordict
