"""PEARL's context encoder: a Gaussian factor per transition, the posterior their product.

PEARL (Rakelly et al. 2019) infers a task variable ``z`` from a set of transitions
``c = {(o_n, a_n, r_n, o'_n)}``: an MLP maps each transition to the mean and the
variance (through a softplus) of a Gaussian factor ``Psi(z | c_n)``, and the posterior
is their normalised product,

``q(z | c) = N(mu, sigma^2)``, ``1 / sigma^2 = sum_n 1 / sigma_n^2``,
``mu = sigma^2 * sum_n mu_n / sigma_n^2``

(per dimension), which depends on the context only through two sums: it is invariant
to the order of the transitions, and it can be updated one transition at a time. As
in PEARL's code the product has no prior factor (an empty context gives the prior
``N(0, I)``) and the factors' variances are clamped at ``min_variance``.

:class:`PEARLContextEncoder` has two paths:

* :meth:`PEARLContextEncoder.posterior` (training): tensors of a ``[B, T]`` window and
  a ``[B, T]`` weight (which transitions form each row's context) in, the ``[B, C]``
  posterior out;
* the TensorDict ``forward`` (acting, one step at a time): the running sums of the
  episode's transitions so far are the encoder's state (with the previous observation,
  the current ``z`` and the steps since it was drawn); ``z`` is drawn from the prior
  at the episode start (``is_init``), then from the posterior every ``resample_every``
  steps (posterior sampling), under any exploration type (``RANDOM`` when collecting,
  ``DETERMINISTIC`` when evaluating: PEARL samples ``z`` in both). With no exploration
  type set (TorchRL's default interaction, e.g. a collector probing the policy's output)
  ``z`` is the posterior's mean and no random number is drawn, so that such a call does
  not move the random stream (a resumed run then replays the uninterrupted one).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.data import Composite, Unbounded
from torchrl.envs.utils import exploration_type
from torchrl.modules import MLP

from torchrl_gruode import keys
from torchrl_gruode.argcheck import positive_int
from torchrl_gruode.modules.encoders import require_key

__all__ = [
    "PEARLContextEncoder",
    "context_subset",
    "posterior_from_sums",
    "product_of_gaussians",
    "standard_normal_kl",
]


def posterior_from_sums(precision: Tensor, weighted_mean: Tensor) -> tuple[Tensor, Tensor]:
    """``(mean, variance)`` of a product of Gaussians from ``sum 1/var_n`` and ``sum mu_n/var_n``.

    Where ``precision`` is 0 (no factor) the result is the prior ``N(0, 1)``.

    Examples:
        >>> import torch
        >>> mean, var = posterior_from_sums(torch.tensor([4.0, 0.0]), torch.tensor([2.0, 0.0]))
        >>> mean.tolist(), var.tolist()
        ([0.5, 0.0], [0.25, 1.0])
    """
    empty = precision <= 0
    safe = torch.where(empty, torch.ones_like(precision), precision)
    variance = torch.where(empty, torch.ones_like(precision), 1.0 / safe)
    mean = torch.where(empty, torch.zeros_like(weighted_mean), weighted_mean / safe)
    return mean, variance


def product_of_gaussians(
    mean: Tensor, variance: Tensor, weight: Tensor | None = None, *, dim: int = -2
) -> tuple[Tensor, Tensor]:
    """The normalised product of diagonal Gaussian factors along ``dim``: ``(mean, variance)``.

    Args:
        mean, variance: the factors, e.g. ``[B, N, C]``.
        weight: ``[B, N]`` (or broadcastable): 1 for a factor in the product, 0 for one
            left out; None: all.

    Keyword Args:
        dim: the factors' dim (removed from the result).

    Examples:
        >>> import torch
        >>> mean, var = product_of_gaussians(torch.tensor([[0.0], [2.0]]), torch.tensor([[1.0], [1.0]]), dim=0)
        >>> mean.tolist(), var.tolist()  # two unit factors at 0 and 2: N(1, 1/2)
        ([1.0], [0.5])
    """
    precision = 1.0 / variance
    if weight is not None:
        weight = weight.to(precision.dtype)
        while weight.ndim < precision.ndim:
            weight = weight.unsqueeze(-1)
        precision = precision * weight
    return posterior_from_sums(precision.sum(dim), (precision * mean).sum(dim))


def standard_normal_kl(mean: Tensor, variance: Tensor) -> Tensor:
    """``KL(N(mean, variance) || N(0, I))`` of diagonal Gaussians, summed over the last dim.

    Examples:
        >>> import torch
        >>> standard_normal_kl(torch.zeros(2, 3), torch.ones(2, 3)).tolist()
        [0.0, 0.0]
        >>> round(standard_normal_kl(torch.ones(1), torch.ones(1)).item(), 4)
        0.5
    """
    return 0.5 * (variance + mean.pow(2) - 1.0 - variance.log()).sum(-1)


def context_subset(valid: Tensor, size: int | None, *, generator: torch.Generator | None = None) -> Tensor:
    """A ``[B, T]`` mask: ``size`` of the True entries of each row of ``valid``, drawn uniformly
    without replacement (all of them where a row has fewer; None: all).

    Examples:
        >>> import torch
        >>> valid = torch.tensor([[True, True, True, False], [True, False, False, False]])
        >>> chosen = context_subset(valid, 2, generator=torch.Generator().manual_seed(0))
        >>> chosen.sum(-1).tolist(), bool((chosen <= valid).all())
        ([2, 1], True)
        >>> context_subset(valid, 0)
        Traceback (most recent call last):
        ...
        ValueError: a context subset size must be None (all) or an int >= 1, got size=0
    """
    if size is not None and not (isinstance(size, int) and size >= 1):
        raise ValueError(f"a context subset size must be None (all) or an int >= 1, got size={size!r}")
    if size is None or size >= valid.shape[-1]:
        return valid
    scores = torch.rand(valid.shape, generator=generator, device=valid.device)
    scores = scores.masked_fill(~valid, 2.0)  # invalid entries sort last
    idx = scores.topk(size, dim=-1, largest=False).indices
    chosen = torch.zeros_like(valid).scatter(-1, idx, True)
    return chosen & valid


class PEARLContextEncoder(TensorDictModuleBase):
    """PEARL's permutation-invariant context encoder ``q(z | c)``, a product of Gaussian factors.

    Args:
        observation_size: features of the observation.
        action_size: features of the action.

    Keyword Args:
        latent_size: dimensions of ``z`` (PEARL: 5).
        layers: hidden sizes of the per-transition MLP (PEARL: ``[200, 200, 200]``, ReLU).
        next_observation: a transition includes ``o'`` (``(o, a, r, o')``; False:
            ``(o, a, r)``, PEARL's code default ``use_next_obs_in_context=False``).
        resample_every: while acting, draw ``z`` from the posterior every this many
            steps (1: at every step; None: never within an episode); at ``is_init`` it is
            drawn from the prior.
        min_variance: the factors' variances are clamped below at this value (PEARL: 1e-7).
        name: prefix of the keys it writes (``"<name>_context"`` is ``z``, the heads' input;
            ``"<name>_context_loc"``/``"_scale"`` the posterior; its state ``"<name>_pearl_*"``).
        observation_key, prev_action_key, prev_reward_key: what the acting step reads.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> enc = PEARLContextEncoder(2, 1, latent_size=3, layers=(8,))
        >>> obs, act, rew = torch.randn(4, 6, 2), torch.randn(4, 6, 1), torch.randn(4, 6, 1)
        >>> mean, var = enc.posterior(obs, act, rew, obs.roll(-1, 1), torch.ones(4, 6))
        >>> mean.shape, bool((var > 0).all())
        (torch.Size([4, 3]), True)
        >>> step = TensorDict({"observation": torch.zeros(2), "prev_action": torch.zeros(1),
        ...                    "prev_reward": torch.zeros(1), "is_init": torch.ones(1, dtype=torch.bool)}, [])
        >>> for key, spec in enc.make_tensordict_primer().primers.items(True, True):
        ...     _ = step.set(key, spec.zero())
        >>> out = enc(step)
        >>> out["actor_context"].shape, out["actor_context_scale"].tolist()  # the prior at is_init
        (torch.Size([3]), [1.0, 1.0, 1.0])
    """

    def __init__(
        self,
        observation_size: int,
        action_size: int,
        *,
        latent_size: int = 5,
        layers: Sequence[int] = (200, 200, 200),
        next_observation: bool = True,
        resample_every: int | None = 1,
        min_variance: float = 1e-7,
        name: str = "actor",
        observation_key: NestedKey = keys.OBSERVATION,
        prev_action_key: NestedKey = keys.PREV_ACTION,
        prev_reward_key: NestedKey = keys.PREV_REWARD,
    ):
        super().__init__()
        for arg, value in (("observation_size", observation_size), ("action_size", action_size),
                           ("latent_size", latent_size), ("resample_every", resample_every)):
            if arg == "resample_every" and value is None:
                continue
            positive_int(value, arg)
        layers = tuple(layers)
        if not all(isinstance(n, int) and n >= 1 for n in layers):
            raise ValueError(f"layers must be a sequence of layer sizes >= 1, got layers={list(layers)}")
        if not min_variance > 0:
            raise ValueError(f"min_variance must be > 0, got min_variance={min_variance}")
        self.observation_size, self.action_size = observation_size, action_size
        self.latent_size = latent_size
        self.next_observation = bool(next_observation)
        self.resample_every = resample_every
        self.min_variance = float(min_variance)
        self.name = name
        self.initial_state = "zero"  # what the replay buffer and the losses ask of an encoder
        self.observation_key = observation_key
        self.prev_action_key = prev_action_key
        self.prev_reward_key = prev_reward_key
        in_features = observation_size * (1 + self.next_observation) + action_size + 1
        self.mlp = MLP(
            in_features=in_features, out_features=2 * latent_size, num_cells=list(layers),
            activation_class=nn.ReLU,
        )  # fmt: skip
        prefix = f"{name}_pearl"
        self._state_sizes = {
            f"{prefix}_precision": latent_size,  # sum_n 1 / var_n
            f"{prefix}_weighted_mean": latent_size,  # sum_n mu_n / var_n
            f"{prefix}_prev_observation": observation_size,
            f"{prefix}_z": latent_size,
            f"{prefix}_steps": 1,  # steps since z was drawn
        }
        self.in_keys = [observation_key, prev_action_key, prev_reward_key, keys.IS_INIT, *self.state_keys]
        self.out_keys = [self.loc_key, self.scale_key, self.context_key] + [("next", k) for k in self.state_keys]

    # ------------------------------------------------------------------ keys
    @property
    def state_keys(self) -> list[str]:
        """The acting state: the posterior's two sums, the previous observation, ``z``, a step count."""
        return list(self._state_sizes)

    @property
    def context_key(self) -> str:
        """Where ``z`` (what the heads read) is written: ``"<name>_context"``."""
        return f"{self.name}_{keys.CONTEXT}"

    @property
    def loc_key(self) -> str:
        """The posterior's mean."""
        return f"{self.name}_{keys.CONTEXT_LOC}"

    @property
    def scale_key(self) -> str:
        """The posterior's standard deviation."""
        return f"{self.name}_{keys.CONTEXT_SCALE}"

    @property
    def out_features(self) -> int:
        """Width of what the heads read: ``latent_size`` (``z``)."""
        return self.latent_size

    @property
    def is_recurrent(self) -> bool:
        """True: acting carries the running posterior from step to step."""
        return True

    def make_tensordict_primer(self):
        """The env primer of the acting state (zeros: the empty context).

        Examples:
            >>> enc = PEARLContextEncoder(2, 1, latent_size=3, layers=(8,))
            >>> sorted(enc.make_tensordict_primer().primers.keys())[0]
            'actor_pearl_precision'
        """
        from torchrl.envs import TensorDictPrimer

        specs = Composite({k: Unbounded(shape=(n,)) for k, n in self._state_sizes.items()})
        return TensorDictPrimer(specs, expand_specs=True)

    # ------------------------------------------------------------- the math
    def factors(self, observation: Tensor, action: Tensor, reward: Tensor, next_observation: Tensor):
        """``(mean, variance)`` of each transition's Gaussian factor (any batch shape)."""
        parts = [observation, action, reward] + ([next_observation] if self.next_observation else [])
        mean, raw = self.mlp(torch.cat(parts, -1)).chunk(2, -1)
        return mean, nn.functional.softplus(raw).clamp_min(self.min_variance)

    def posterior(
        self,
        observation: Tensor,
        action: Tensor,
        reward: Tensor,
        next_observation: Tensor,
        weight: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """``q(z | c)`` of each row of a ``[B, T]`` window: ``(mean, variance)``, ``[B, C]``.

        The context of row ``b`` is the transitions ``t`` with ``weight[b, t] = 1``
        (``(o_t, a_t, r_{t+1}, o_{t+1})``: pass the step's reward and the next observation).
        """
        mean, variance = self.factors(observation, action, reward, next_observation)
        return product_of_gaussians(mean, variance, weight, dim=-2)

    # ---------------------------------------------------------------- acting
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One acting step: add the transition that led here to the sums, maybe draw ``z``."""
        fix = "Append agent.primers (the encoder's make_tensordict_primer()) to the env."
        obs = tensordict.get(self.observation_key)
        prev_action = require_key(tensordict, self.prev_action_key, "The env must write prev_action.")
        prev_reward = require_key(tensordict, self.prev_reward_key, "The env must write prev_reward.")
        is_init = require_key(tensordict, keys.IS_INIT, "Append torchrl.envs.InitTracker() to the env.")
        precision, weighted, prev_obs, z, steps = (require_key(tensordict, k, fix) for k in self.state_keys)
        with torch.no_grad():
            fresh = is_init.reshape(*obs.shape[:-1], 1).bool()
            mean_n, var_n = self.factors(prev_obs, prev_action, prev_reward, obs)
            keep = (~fresh).to(precision.dtype)  # no transition has led to an episode's first step
            precision = keep * (precision + 1.0 / var_n)
            weighted = keep * (weighted + mean_n / var_n)
            mean, variance = posterior_from_sums(precision, weighted)
            steps = keep * (steps + 1)
            draw = fresh if self.resample_every is None else fresh | (steps >= self.resample_every)
            scale = variance.sqrt()
            if exploration_type() is None:  # no exploration type set (a collector's probe): no draw
                sample = mean
            else:
                sample = mean + scale * torch.randn(mean.shape, dtype=mean.dtype, device=mean.device)
            z = torch.where(draw, sample, z)
            steps = torch.where(draw, torch.zeros_like(steps), steps)
        tensordict.set(self.loc_key, mean)
        tensordict.set(self.scale_key, scale)
        tensordict.set(self.context_key, z)
        for key, value in zip(self.state_keys, (precision, weighted, obs, z, steps)):
            tensordict.set(("next", key), value)
        return tensordict
