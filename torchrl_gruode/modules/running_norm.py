"""Running moments of a network's inputs, and a network that reads its inputs normalised by them.

On-policy VariBAD's policy reads its state and its belief normalised by running moments
(its code's ``norm_state_for_policy``, ``norm_latent_for_policy``: ``RunningMeanStd``,
updated once per iteration from the collected batch, before the PPO epochs);
OpenAI baselines' ``VecNormalize`` keeps the same moments of the discounted return
(RL2's and VariBAD's ``normalize_reward``). :class:`RunningNorm` holds them as buffers
(so checkpoints keep them and the acting policy's cached weights see every update) and
merges each batch by Chan et al.'s parallel formula. Written here because TorchRL's
``VecNorm`` / ``ObservationNorm`` are env transforms that normalise what the env returns,
at every step; the belief is not an env output, and VariBAD's moments move once per
batch, from the batch's inputs, by the update's choice.

Examples:
    >>> import torch
    >>> norm = RunningNorm(2)
    >>> norm.update(torch.tensor([[1.0, 10.0], [3.0, 30.0]]))
    >>> [round(v, 2) for v in norm.mean.tolist()], [round(v, 1) for v in norm(torch.tensor([[2.0, 20.0]]))[0].tolist()]
    ([2.0, 20.0], [0.0, 0.0])
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["NormalizedInputs", "RunningNorm", "find_input_norm"]


class RunningNorm(nn.Module):
    """Running mean and variance of ``size`` features; ``forward(x) = (x - mean) / sqrt(var + eps)``.

    Starts at mean 0, variance 1 and a count of ``count_init`` (baselines' and VariBAD's
    ``epsilon=1e-4``), so a first batch almost sets them.

    Args:
        size: the feature count (``()`` for a scalar, e.g. the return).

    Keyword Args:
        unbiased: each batch's variance with Bessel's correction (VariBAD's
            ``RunningMeanStd``, ``torch.var``) or without (baselines', ``np.var``).
        eps: added to the variance before the square root (1e-8, both).
        count_init: the prior count.
        dtype: of the moments (float64 for the return's, as baselines').

    Examples:
        >>> import torch
        >>> norm = RunningNorm((), unbiased=False, dtype=torch.float64)
        >>> norm.update(torch.tensor([0.0, 2.0]))  # mean 1, variance 1 (ddof 0), nearly all the weight
        >>> round(float(norm.mean), 3), round(float(norm.var), 3), norm.count.dtype
        (1.0, 1.0, torch.float64)
    """

    def __init__(
        self, size: int | tuple = (), *, unbiased: bool = True, eps: float = 1e-8, count_init: float = 1e-4,
        dtype: torch.dtype = torch.float32,
    ):  # fmt: skip
        super().__init__()
        shape = (size,) if isinstance(size, int) else tuple(size)
        self.unbiased = bool(unbiased)
        self.eps = float(eps)
        self.register_buffer("mean", torch.zeros(shape, dtype=dtype))
        self.register_buffer("var", torch.ones(shape, dtype=dtype))
        self.register_buffer("count", torch.tensor(float(count_init), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        """Merge the samples of ``x`` (``[..., *size]``: every leading entry one sample) in place."""
        x = x.reshape(-1, *self.mean.shape).to(self.mean.dtype)
        n = x.shape[0]
        if n == 0:
            return
        batch_mean = x.mean(0)
        batch_var = x.var(0, unbiased=self.unbiased) if n > 1 or not self.unbiased else torch.zeros_like(batch_mean)
        total = self.count + n
        delta = batch_mean - self.mean
        m2 = self.var * self.count + batch_var * n + delta.pow(2) * self.count * n / total
        self.mean.add_((delta * n / total).to(self.mean.dtype))
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def scale(self) -> Tensor:
        """``1 / sqrt(var + eps)``."""
        return (self.var + self.eps).rsqrt()

    def forward(self, x: Tensor) -> Tensor:
        return (x - self.mean.to(x.dtype)) * self.scale().to(x.dtype)


class NormalizedInputs(nn.Module):
    """``net(*inputs)`` with the inputs normalised by one :class:`RunningNorm` over their
    concatenation: a head on ``(observation, context)`` reading both normalised.

    Examples:
        >>> import torch
        >>> from torchrl.modules import MLP
        >>> net = NormalizedInputs(RunningNorm(3), MLP(in_features=3, out_features=1, num_cells=[8]))
        >>> net(torch.zeros(4, 2), torch.zeros(4, 1)).shape  # TorchRL's MLP concatenates its inputs
        torch.Size([4, 1])
    """

    def __init__(self, norm: RunningNorm, net: nn.Module):
        super().__init__()
        self.norm = norm
        self.net = net

    def forward(self, *inputs: Tensor) -> Tensor:
        if len(inputs) == 1:
            return self.net(self.norm(inputs[0]))
        sizes = [x.shape[-1] for x in inputs]  # each input normalised, then passed on as it came
        return self.net(*self.norm(torch.cat(inputs, -1)).split(sizes, -1))


def find_input_norm(module: nn.Module) -> RunningNorm | None:
    """The :class:`RunningNorm` of the first :class:`NormalizedInputs` inside ``module``, or None.

    Examples:
        >>> find_input_norm(torch.nn.Linear(2, 2)) is None
        True
    """
    for sub in module.modules():
        if isinstance(sub, NormalizedInputs):
            return sub.norm
    return None
