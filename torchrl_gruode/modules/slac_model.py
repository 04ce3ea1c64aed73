"""SLAC's sequential latent variable model (Lee et al. 2020), for vector observations.

Two latent levels per step, ``z1_t`` (small) and ``z2_t`` (large), as SLAC's
model:

* first step of an episode (or of a window the filter was not warmed into):
  prior ``p(z1_1) = N(0, I)``, posterior ``q(z1_1 | x_1)``;
* later steps: prior ``p(z1_t | z2_{t-1}, a_{t-1})``, posterior
  ``q(z1_t | x_t, z2_{t-1}, a_{t-1})``;
* ``z2`` is Gaussian given ``z1`` and the previous step, ``p(z2_1 | z1_1)`` and
  ``p(z2_t | z1_t, z2_{t-1}, a_{t-1})``, one network **shared** by the prior and the
  posterior (as in SLAC: only ``z1`` has a separate posterior);
* decoders: ``p(x_t | z1_t, z2_t)`` and ``p(r_t | z_{t-1}, a_{t-1}, z1_t, z2_t)`` with
  ``z = (z1, z2)`` (the previous step's latent from the posterior), Gaussians whose
  scales are predicted with their means.

**Vector observations, as Han et al. 2019 port SLAC** (their public code,
``alternatives/slac.py`` and ``alternatives/run_experiment_slac.py`` of VRM's
repository): SLAC's convolutional image encoder and decoder become MLPs on the
observation vector, and the defaults are that port's choices:

* ``activation="tanh"``: the model's MLPs are Tanh (``model_act_fn = nn.Tanh``; SLAC's
  image model and the port's actor and critic are ReLU: ``activation="relu"``);
* ``observation_std=None``: the observation decoder **predicts** its scale,
  ``softplus(.) + 0.01`` (the port's ``sigx='auto'`` and ``SIG_MIN``; the reward decoder's
  scale has the same floor). A number fixes it instead, as SLAC's image decoder
  (``sqrt(0.1)``);
* ``decode_from="prior"``: the decoders read ``z1_t`` sampled from the **prior**
  ``p(z1_t | z2_{t-1}, a_{t-1})`` (``N(0, I)`` at a first step), with ``z2_t`` from the
  posterior chain, as the port decodes ``x`` (and ``r``) from ``(z_p, d)``;
  ``"posterior"`` reads the posterior sample of ``z1_t``, SLAC's ELBO.

Every conditional is one MLP giving the Gaussian's mean and scale (the port has a
network for each). **Irregular observation times:** with ``use_dt=True`` the
interval ``dt_t`` between observation ``t - 1`` and ``t`` is an extra input of every
transition (the ``z1`` prior and posterior, the ``z2`` transition and the reward
model), the way the encoders of this library receive it; the first step has no
interval. **Warm starts:** :meth:`SLACModel.infer` takes the latent of the step
before a window (``initial``), so a filter run over burn-in steps carries on into
the window (the loss's ``burn_in``).

Tensors in, tensors out: the TensorDict plumbing is the loss's
(:class:`~torchrl_gruode.objectives.slac.SLACLoss`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torchrl.modules import MLP

from torchrl_gruode.argcheck import positive_int

__all__ = ["ACTIVATIONS", "DECODE_FROM", "DECODER_MIN_SCALE", "GaussianMLP", "LatentSequence", "SLACModel",
           "shift_right"]  # fmt: skip

#: The model's activation options (``activation``): Han et al.'s port's Tanh, SLAC's ReLU.
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}
#: Which ``z1_t`` the decoders read (``decode_from``): the port's prior sample, SLAC's posterior one.
DECODE_FROM = ("prior", "posterior")
#: The floor of the decoders' predicted scales (the port's ``SIG_MIN``).
DECODER_MIN_SCALE = 1e-2


def shift_right(x: Tensor) -> Tensor:
    """``y[:, t] = x[:, t - 1]`` along the time dim (dim 1), zeros at the first step.

    Examples:
        >>> shift_right(torch.arange(3.0).view(1, 3, 1)).flatten().tolist()
        [0.0, 0.0, 1.0]
    """
    return torch.cat([torch.zeros_like(x[:, :1]), x[:, :-1]], 1)


class GaussianMLP(nn.Module):
    """A diagonal Gaussian whose parameters an MLP reads off the concatenated inputs.

    Args:
        in_features: features of the concatenated inputs.
        out_features: dimensions of the Gaussian.
        layers: hidden layer sizes.

    Keyword Args:
        fixed_scale: a constant scale (the MLP then gives only the mean), or None:
            the scale is ``softplus(.) + min_scale``, predicted with the mean.
        min_scale: the floor of a predicted scale.
        activation_class: the hidden layers' activation (Tanh: Han et al.'s port of SLAC).

    Examples:
        >>> net = GaussianMLP(3, 2, (8,))
        >>> loc, scale = net(torch.zeros(5, 1), torch.zeros(5, 2))
        >>> loc.shape, bool((scale > 0).all())
        (torch.Size([5, 2]), True)
        >>> GaussianMLP(3, 2, (8,), fixed_scale=0.5)(torch.zeros(1, 3))[1].tolist()
        [[0.5, 0.5]]
        >>> type(GaussianMLP(3, 2, (8,), activation_class=nn.ReLU).mlp[1]).__name__
        'ReLU'
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        layers: Sequence[int],
        *,
        fixed_scale: float | None = None,
        min_scale: float = 1e-5,
        activation_class: type[nn.Module] = nn.Tanh,
    ):
        super().__init__()
        self.out_features = int(out_features)
        self.fixed_scale = None if fixed_scale is None else float(fixed_scale)
        self.min_scale = float(min_scale)
        out = self.out_features * (1 if fixed_scale is not None else 2)
        self.mlp = MLP(
            in_features=in_features, out_features=out, num_cells=list(layers), activation_class=activation_class
        )

    def forward(self, *inputs: Tensor) -> tuple[Tensor, Tensor]:
        """``(loc, scale)`` of the Gaussian given the inputs (concatenated along the last dim)."""
        out = self.mlp(torch.cat(inputs, -1) if len(inputs) > 1 else inputs[0])
        if self.fixed_scale is not None:
            return out, torch.full_like(out, self.fixed_scale)
        loc, raw = out.chunk(2, -1)
        return loc, nn.functional.softplus(raw) + self.min_scale


@dataclass
class LatentSequence:
    """What :meth:`SLACModel.infer` gives for a ``[B, T]`` window (every tensor ``[B, T, .]``).

    Attributes:
        z1, z2: reparameterised posterior samples of the two latent levels.
        posterior_loc, posterior_scale: ``q(z1_t | ...)``.
        prior_loc, prior_scale: ``p(z1_t | ...)`` (``N(0, I)`` at first steps), evaluated
            at the posterior samples of the previous step.
        first: ``[B, T]`` the steps that started from the first-step distributions.
        z1_prior: a reparameterised sample of ``p(z1_t | ...)`` (``decode_from="prior"``).
        initial: ``[B, z1 + z2]`` the latent of the step before the window (a warmed
            filter), or None (the window's first step is a first step).

    Examples:
        >>> model = SLACModel(3, 1, z1_size=2, z2_size=4, layers=(8,))
        >>> seq = model.infer(torch.randn(2, 5, 3), torch.zeros(2, 5, 1), torch.zeros(2, 5, dtype=torch.bool))
        >>> seq.z1.shape, seq.z2.shape, seq.latent.shape, seq.initial is None
        (torch.Size([2, 5, 2]), torch.Size([2, 5, 4]), torch.Size([2, 5, 6]), True)
    """

    z1: Tensor
    z2: Tensor
    posterior_loc: Tensor
    posterior_scale: Tensor
    prior_loc: Tensor
    prior_scale: Tensor
    first: Tensor
    z1_prior: Tensor
    initial: Tensor | None = None

    @property
    def latent(self) -> Tensor:
        """``concat(z1, z2)``: what SLAC's critic reads."""
        return torch.cat([self.z1, self.z2], -1)

    @property
    def previous_latent(self) -> Tensor:
        """``concat(z1, z2)`` of each step's previous step (``initial``, or zeros, before the first)."""
        z = self.latent
        start = torch.zeros_like(z[:, 0]) if self.initial is None else self.initial
        return torch.cat([start.unsqueeze(1), z[:, :-1]], 1)


class SLACModel(nn.Module):
    """SLAC's two-level latent model of observations and rewards (see the module's docstring).

    Args:
        observation_size: features of the observation ``x``.
        action_size: features of the action.

    Keyword Args:
        z1_size, z2_size: dimensions of the two latent levels (SLAC: 32 and 256).
        layers: hidden sizes of every conditional's MLP (SLAC: [256, 256]).
        activation: ``"tanh"`` (Han et al.'s port) or ``"relu"`` (SLAC's image model).
        observation_std: the observation decoder's fixed scale (SLAC's image decoder:
            ``sqrt(0.1)``), or None: predicted, ``softplus + 0.01`` (the port's ``sigx='auto'``).
        decode_from: the ``z1_t`` the decoders read: ``"prior"`` (a sample of the prior, the
            port's) or ``"posterior"`` (SLAC's ELBO).
        use_dt: the transitions also read the step's interval ``dt`` (irregular tasks).

    Examples:
        >>> model = SLACModel(3, 1, z1_size=2, z2_size=4, layers=(8,))
        >>> obs, act = torch.randn(2, 5, 3), torch.randn(2, 5, 1)
        >>> is_init = torch.zeros(2, 5, dtype=torch.bool)
        >>> seq = model.infer(obs, shift_right(act), is_init)
        >>> seq.latent.shape, seq.first[:, 0].all().item()  # a window's first step starts afresh
        (torch.Size([2, 5, 6]), True)
        >>> warm = model.infer(obs, shift_right(act), is_init, initial=seq.latent[:, -1])
        >>> warm.first.any().item()  # carried on from the step before: no first step
        False
        >>> SLACModel(3, 1, decode_from="mean")
        Traceback (most recent call last):
        ...
        ValueError: decode_from='mean' is not supported; expected one of ('prior', 'posterior')
    """

    def __init__(
        self,
        observation_size: int,
        action_size: int,
        *,
        z1_size: int = 32,
        z2_size: int = 256,
        layers: Sequence[int] = (256, 256),
        activation: str = "tanh",
        observation_std: float | None = None,
        decode_from: str = "prior",
        use_dt: bool = False,
    ):
        super().__init__()
        for name, value in (("observation_size", observation_size), ("action_size", action_size),
                            ("z1_size", z1_size), ("z2_size", z2_size)):  # fmt: skip
            positive_int(value, name)
        layers = tuple(layers)
        if not all(isinstance(n, int) and n >= 1 for n in layers):
            raise ValueError(f"layers must be a sequence of layer sizes >= 1, got layers={list(layers)}")
        if observation_std is not None and not observation_std > 0:
            raise ValueError(f"observation_std must be > 0 or None, got observation_std={observation_std}")
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation={activation!r} is not supported; expected one of {tuple(ACTIVATIONS)}")
        if decode_from not in DECODE_FROM:
            raise ValueError(f"decode_from={decode_from!r} is not supported; expected one of {DECODE_FROM}")
        self.observation_size, self.action_size = observation_size, action_size
        self.z1_size, self.z2_size = z1_size, z2_size
        self.activation, self.decode_from = activation, decode_from
        self.use_dt = bool(use_dt)
        act = {"activation_class": ACTIVATIONS[activation]}
        step = action_size + int(self.use_dt)  # what every transition reads besides the latents: a_{t-1}, [dt_t]
        self.z1_first_posterior = GaussianMLP(observation_size, z1_size, layers, **act)
        self.z2_first = GaussianMLP(z1_size, z2_size, layers, **act)
        self.z1_prior = GaussianMLP(z2_size + step, z1_size, layers, **act)
        self.z1_posterior = GaussianMLP(observation_size + z2_size + step, z1_size, layers, **act)
        self.z2_transition = GaussianMLP(z1_size + z2_size + step, z2_size, layers, **act)
        self.observation_decoder = GaussianMLP(
            z1_size + z2_size, observation_size, layers, fixed_scale=observation_std,
            min_scale=DECODER_MIN_SCALE, **act,
        )  # fmt: skip
        self.reward_decoder = GaussianMLP(2 * (z1_size + z2_size) + step, 1, layers, min_scale=DECODER_MIN_SCALE,
                                          **act)  # fmt: skip

    @property
    def latent_size(self) -> int:
        """``z1_size + z2_size``."""
        return self.z1_size + self.z2_size

    def _step_inputs(self, prev_action: Tensor, dt: Tensor | None) -> Tensor:
        if self.use_dt:
            if dt is None:
                raise ValueError("this SLACModel was built with use_dt=True: pass the steps' dt")
            return torch.cat([prev_action, dt.reshape(*prev_action.shape[:-1], 1)], -1)
        return prev_action

    def infer(
        self,
        observation: Tensor,
        prev_action: Tensor,
        is_init: Tensor,
        dt: Tensor | None = None,
        initial: Tensor | None = None,
    ) -> LatentSequence:
        """Filter a ``[B, T]`` window: posterior samples of ``z1``, ``z2`` and the ``z1`` priors.

        Args:
            observation: ``[B, T, obs]``.
            prev_action: ``[B, T, act]``, ``a_{t-1}`` (read only where a step is not first).
            is_init: ``[B, T]`` or ``[B, T, 1]`` episode starts.
            dt: ``[B, T, 1]`` intervals since the previous observation (with ``use_dt``).
            initial: ``[B, z1 + z2]``, the latent of the step before the window (e.g. the last
                of a filter run over burn-in steps): the window's first step then carries on
                from it unless an episode starts there. None: the window's first step is a
                first step (no state crosses a window start).
        """
        b, t = observation.shape[:2]
        first = is_init.reshape(b, t).clone()
        if initial is None:
            first[:, 0] = True
            z2_prev = observation.new_zeros(b, self.z2_size)
        else:
            z2_prev = initial[..., self.z1_size :]
        z2_start = z2_prev
        step_in = self._step_inputs(prev_action, dt)
        # the first-step posterior reads x_t only: all steps at once
        first_loc, first_scale = self.z1_first_posterior(observation)
        eps1 = torch.randn(b, t, self.z1_size, device=observation.device, dtype=observation.dtype)
        eps2 = torch.randn(b, t, self.z2_size, device=observation.device, dtype=observation.dtype)
        z1s, z2s, locs, scales = [], [], [], []
        # which steps have a first step in some sequence / are first in all (one sync for all)
        any_first, all_first = first.any(0).tolist(), first.all(0).tolist()
        for i in range(t):
            f = first[:, i].unsqueeze(-1)
            loc, scale = first_loc[:, i], first_scale[:, i]
            if not all_first[i]:
                t_loc, t_scale = self.z1_posterior(observation[:, i], z2_prev, step_in[:, i])
                if any_first[i]:
                    t_loc, t_scale = torch.where(f, loc, t_loc), torch.where(f, scale, t_scale)
                loc, scale = t_loc, t_scale
            z1 = loc + scale * eps1[:, i]
            if all_first[i]:
                z2_loc, z2_scale = self.z2_first(z1)
            else:
                z2_loc, z2_scale = self.z2_transition(z1, z2_prev, step_in[:, i])
                if any_first[i]:
                    f_loc, f_scale = self.z2_first(z1)
                    z2_loc, z2_scale = torch.where(f, f_loc, z2_loc), torch.where(f, f_scale, z2_scale)
            z2 = z2_loc + z2_scale * eps2[:, i]
            z1s.append(z1), z2s.append(z2), locs.append(loc), scales.append(scale)
            z2_prev = z2
        z1, z2 = torch.stack(z1s, 1), torch.stack(z2s, 1)
        # the learned priors read the previous step's posterior samples: all steps at once
        p_loc, p_scale = self.z1_prior(torch.cat([z2_start.unsqueeze(1), z2[:, :-1]], 1), step_in)
        f = first.unsqueeze(-1)
        prior_loc = torch.where(f, torch.zeros_like(p_loc), p_loc)
        prior_scale = torch.where(f, torch.ones_like(p_scale), p_scale)
        z1_prior = prior_loc + prior_scale * torch.randn_like(prior_loc)
        return LatentSequence(
            z1=z1, z2=z2, posterior_loc=torch.stack(locs, 1), posterior_scale=torch.stack(scales, 1),
            prior_loc=prior_loc, prior_scale=prior_scale, first=first, z1_prior=z1_prior, initial=initial,
        )  # fmt: skip

    def decoder_latent(self, seq: LatentSequence) -> Tensor:
        """``concat(z1_t, z2_t)`` as the decoders read it: ``z1_t`` the prior sample
        (``decode_from="prior"``) or the posterior one, ``z2_t`` the posterior's.

        Examples:
            >>> model = SLACModel(2, 1, z1_size=2, z2_size=3, layers=(4,), decode_from="posterior")
            >>> seq = model.infer(torch.randn(1, 3, 2), torch.zeros(1, 3, 1), torch.zeros(1, 3, dtype=torch.bool))
            >>> torch.equal(model.decoder_latent(seq), seq.latent)
            True
        """
        z1 = seq.z1_prior if self.decode_from == "prior" else seq.z1
        return torch.cat([z1, seq.z2], -1)

    def decode_observation(self, seq: LatentSequence) -> tuple[Tensor, Tensor]:
        """``(loc, scale)`` of ``p(x_t | z1_t, z2_t)`` at every step (:meth:`decoder_latent`)."""
        return self.observation_decoder(self.decoder_latent(seq))

    def decode_reward(
        self, seq: LatentSequence, prev_action: Tensor, dt: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """``(loc, scale)`` of ``p(r_t | z_{t-1}, a_{t-1}, [dt_t], z1_t, z2_t)``, the reward received on
        arriving at step ``t`` (``z_{t-1}`` the posterior's, ``z_t`` :meth:`decoder_latent`;
        meaningless at first steps, which have no previous latent)."""
        return self.reward_decoder(seq.previous_latent, self._step_inputs(prev_action, dt), self.decoder_latent(seq))
