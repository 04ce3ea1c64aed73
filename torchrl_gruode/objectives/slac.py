"""SLAC (Lee et al. 2020) on vector observations: the latent model's ELBO and SAC on its latents.

**The ELBO** of a ``[slices, time]`` window, for the model of
:class:`~torchrl_gruode.modules.slac_model.SLACModel` (steps ``t`` of the window,
``z_t = (z1_t, z2_t)`` sampled from the filtering posterior):

``sum_t E_q[log p(x_t | z_t)] + sum_{t not first} E_q[log p(r_t | z_{t-1}, a_{t-1}, z_t)]
- model_kl_weight * sum_t KL(q(z1_t | .) || p(z1_t | .))``

with the KL of the two diagonal Gaussians in closed form (``N(0, I)`` the prior
at a first step) and the likelihoods those of the decoders' Gaussians, one
reparameterised sample per step. The decoders read ``z1_t`` as the model's
``decode_from`` says: by default a sample of its prior (Han et al.'s port of SLAC to
vector observations), ``"posterior"`` the posterior sample (SLAC's ELBO, as written
above). Padded steps are left out; ``r_t`` is the
reward received on arriving at step ``t`` (``("next", "reward")`` of step
``t - 1``). As SLAC's code, the terms are summed over the steps of a window
and averaged over windows; the negative ELBO trains the model only.

**SAC** (TorchRL's ``SACLoss`` terms): the critic ``Q(z_t, a_t)`` reads the
model's posterior samples **detached** (the RL losses give the model no
gradient), with the target ``r + gamma * (min_j Q'_j(z_{t+1}, a') - alpha log
pi(a' | h_{t+1}))``; the actor ``pi(a | o_t, h_t)`` reads the history of
observations, actions and rewards through the library's context encoder (any
core: ``encoder=gru``, ``gruode``, ... on the command line; SLAC's own actor is
a feed-forward net over the last observations and actions) and is trained by
the actor loss (plus the encoder's context KL, ``loss.kl_weight``); the model
gets no gradient from it either. The critic has no encoder, so there are no
target encoders (only the Q heads' Polyak copies).

**Pre-training.** For its first ``pretrain_updates`` updates the loss returns the
model's terms only (SLAC pre-trains its model on the random-action data
before the RL updates start; Han et al.'s port for 5000 updates); the count is a
buffer of the loss, saved with it.

**Burn-in** (``burn_in``, the recipes' ``encoder.burn_in``): the first ``burn_in``
steps of a window warm the model's filter, as they warm the actor's encoder: the
model filters them without gradient, and the window's loss steps carry on from the
last one's latent (:meth:`SLACModel.infer`'s ``initial``) instead of restarting from
the first-step distributions. They are left out of the ELBO: its observation and KL
terms cover the ``T - burn_in`` loss steps, as without warming; its reward term
gains the first loss step, which now has a previous step (``r`` received on arriving
there, decoded from the last burn-in latent). SLAC and Han et al.'s port have no
burn-in (a window always starts afresh): ``burn_in=0``, the default, is theirs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor, nn

from torchrl_gruode import keys
from torchrl_gruode.modules.slac_model import LatentSequence, SLACModel, shift_right
from torchrl_gruode.objectives.context_kl import gaussian_kl
from torchrl_gruode.objectives.model_phases import ModelPhases
from torchrl_gruode.objectives.recurrent import shift_left, slice_mask
from torchrl_gruode.objectives.sac import RecurrentSACLoss

__all__ = ["MODEL_TERMS", "SLACLoss", "gaussian_log_likelihood", "latent_elbo"]

#: The model's loss terms (``loss_*``) and their unweighted logged values.
MODEL_TERMS = (
    "loss_observation_reconstruction", "observation_nll",
    "loss_reward_reconstruction", "reward_nll",
    "loss_kl_latent", "kl_latent",
)  # fmt: skip


def gaussian_log_likelihood(x: Tensor, loc: Tensor, scale: Tensor) -> Tensor:
    """``log N(x; loc, diag(scale**2))``, summed over the last dim (closed form).

    ``-(x - loc)**2 / (2 scale**2) - log(scale) - log(2 pi) / 2`` per dimension.

    Examples:
        >>> round(gaussian_log_likelihood(torch.zeros(1), torch.zeros(1), torch.ones(1)).item(), 4)
        -0.9189
        >>> gaussian_log_likelihood(torch.zeros(2, 3), torch.zeros(2, 3), torch.ones(2, 3)).shape
        torch.Size([2])
    """
    z = (x - loc) / scale
    return (-0.5 * z.pow(2) - scale.log() - 0.5 * math.log(2 * math.pi)).sum(-1)


def latent_elbo(
    model: SLACModel,
    seq: LatentSequence,
    observation: Tensor,
    prev_action: Tensor,
    prev_reward: Tensor,
    mask: Tensor,
    dt: Tensor | None = None,
) -> dict[str, Tensor]:
    """The three ELBO terms of a window, each summed over its steps and averaged over windows.

    Args:
        model: the model that filtered the window into ``seq``.
        seq: :meth:`SLACModel.infer`'s output.
        observation, prev_action: ``[B, T, .]``, as given to ``infer``.
        prev_reward: ``[B, T, 1]``, the reward received on arriving at each step.
        mask: ``[B, T]`` real (not padded) steps.
        dt: the intervals (models with ``use_dt``).

    Returns:
        ``{"observation_nll", "reward_nll", "kl"}``: ``-sum_t log p(x_t | z_t)``,
        ``-sum_t log p(r_t | .)`` over steps with a previous step, ``sum_t KL_t``.

    Examples:
        >>> from torchrl_gruode.modules.slac_model import SLACModel
        >>> model = SLACModel(2, 1, z1_size=2, z2_size=3, layers=(4,))
        >>> obs, act, rew = torch.randn(3, 4, 2), torch.randn(3, 4, 1), torch.randn(3, 4, 1)
        >>> mask = torch.ones(3, 4, dtype=torch.bool)
        >>> seq = model.infer(obs, act, torch.zeros(3, 4, dtype=torch.bool))
        >>> terms = latent_elbo(model, seq, obs, act, rew, mask)
        >>> sorted(terms), bool(terms["kl"] >= 0)
        (['kl', 'observation_nll', 'reward_nll'], True)
    """
    n = mask.shape[0]
    zero = torch.zeros((), device=mask.device)
    obs_ll = gaussian_log_likelihood(observation, *model.decode_observation(seq))
    rew_ll = gaussian_log_likelihood(prev_reward, *model.decode_reward(seq, prev_action, dt))
    kl = gaussian_kl(seq.posterior_loc, seq.posterior_scale, seq.prior_loc, seq.prior_scale)
    with_prev = mask & ~seq.first
    return {
        "observation_nll": -torch.where(mask, obs_ll, zero).sum() / n,
        "reward_nll": -torch.where(with_prev, rew_ll, zero).sum() / n,
        "kl": torch.where(mask, kl, zero).sum() / n,
    }


class SLACLoss(ModelPhases, RecurrentSACLoss):
    """SAC on SLAC's latents, plus the model's ELBO (see the module's docstring).

    Args:
        actor_network: the SAC actor head on ``(observation, actor context)``.
        qvalue_network: the Q head on ``(latent, action)``, reading the latent at the
            critic context key.
        actor_encoder: the :class:`~torchrl_gruode.modules.ContextEncoder` of the actor's
            history (the loss's one encoder).

    Keyword Args:
        model: the :class:`~torchrl_gruode.modules.slac_model.SLACModel`.
        model_kl_weight: the weight of the KL term of the ELBO (1: the ELBO).
        pretrain_updates: updates with the model's terms only, before SAC starts.
        dt_key: where the model reads the intervals (a model with ``use_dt``).
        others: as :class:`~torchrl_gruode.objectives.RecurrentSACLoss` (``kl_weight``,
            ``kl_prior``, ``kl_reduction``: the actor encoder's context KL), but no
            ``target_encoders`` (the critic reads the model, which has no target copy).

    Output terms: SAC's (``loss_qvalue``, ``loss_actor``, ``loss_alpha``, ...), the actor
    encoder's context KL ``loss_kl_actor`` (``kl_actor`` unweighted), and the model's
    :data:`MODEL_TERMS`; ``model_updates`` counts the updates the model had so far.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> agent = make_agent(3, 1, algo="slac", encoder="gru", hidden_size=8, z1_size=2,
        ...                    z2_size=4, model_layers=(8,), num_cells=(8,))
        >>> loss = agent.loss
        >>> type(loss).__name__, loss.shared_encoder, loss.model.latent_size
        ('SLACLoss', True, 6)
        >>> loss.out_keys[-6:] == list(MODEL_TERMS)
        True
    """

    @dataclass
    class _AcceptedKeys(RecurrentSACLoss._AcceptedKeys):
        """The recurrent SAC keys and ``dt``, the interval the model reads (``use_dt``)."""

        dt: NestedKey = keys.DT

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        actor_network,
        qvalue_network,
        actor_encoder,
        *,
        model: SLACModel,
        model_kl_weight: float = 1.0,
        pretrain_updates: int = 0,
        **sac_options,
    ):
        sac_options.pop("target_encoders", None)
        super().__init__(actor_network, qvalue_network, actor_encoder, None, target_encoders=False,
                         **sac_options)  # fmt: skip
        self.model = model
        self.model_kl_weight = float(model_kl_weight)
        self.init_model_phases(pretrain_updates)

    @property
    def in_keys(self) -> list[NestedKey]:
        """SAC's batch keys, and ``dt`` when the model reads it."""
        base = super().in_keys
        model = self.__dict__.get("_modules", {}).get("model")
        if model is not None and model.use_dt and self.tensor_keys.dt not in base:
            base.append(self.tensor_keys.dt)
        return base

    @property
    def out_keys(self) -> list[str]:
        """SAC's terms, the actor encoder's KL and :data:`MODEL_TERMS`."""
        selected = self.__dict__.get("_out_keys")
        if selected is not None:
            return selected
        return [*self._terms, "loss_kl_actor", "kl_actor", *MODEL_TERMS]

    @out_keys.setter
    def out_keys(self, values) -> None:
        self._out_keys = values

    def model_parameters(self) -> list[nn.Parameter]:
        """The latent model's parameters (the optimiser's ``model`` group)."""
        return list(self.model.parameters())

    # --------------------------------------------------------------- model
    def _model_inputs(self, batch: TensorDictBase) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Tensor]:
        """``(observation, a_{t-1}, is_init, dt, r_t)`` of the whole window (burn-in included),
        the previous action and reward shifted before the burn-in is cut off."""
        k = self.tensor_keys
        dt = batch.get(k.dt) if self.model.use_dt else None
        return (batch.get(k.observation), shift_right(batch.get(k.action)), batch.get(k.is_init), dt,
                shift_right(batch.get(("next", k.reward))))  # fmt: skip

    def infer(self, batch: TensorDictBase) -> LatentSequence:
        """The model's posterior over the loss steps of a ``[slices, time]`` batch, the filter
        warmed (no gradient) on the first ``burn_in`` steps (see the module's docstring).

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> from torchrl_gruode.agents import make_agent
            >>> loss = make_agent(2, 1, algo="slac", encoder="gru", hidden_size=4, z1_size=2, z2_size=3,
            ...                   model_layers=(4,), num_cells=(4,), burn_in=2).loss
            >>> batch = TensorDict({"observation": torch.randn(3, 6, 2), "action": torch.zeros(3, 6, 1),
            ...                     "is_init": torch.zeros(3, 6, 1, dtype=torch.bool),
            ...                     ("next", "reward"): torch.zeros(3, 6, 1)}, [3, 6])
            >>> seq = loss.infer(batch)
            >>> seq.latent.shape[1], seq.first.any().item()  # 4 loss steps, carried on from the burn-in
            (4, False)
        """
        obs, action, is_init, dt, _ = self._model_inputs(batch)
        n, initial = self.burn_in, None
        if n:
            with torch.no_grad():
                warm = self.model.infer(obs[:, :n], action[:, :n], is_init[:, :n], None if dt is None else dt[:, :n])
            initial = warm.latent[:, -1]
        return self.model.infer(obs[:, n:], action[:, n:], is_init[:, n:], None if dt is None else dt[:, n:],
                                initial=initial)  # fmt: skip

    def model_terms(self, batch: TensorDictBase, seq: LatentSequence | None = None) -> dict[str, Tensor]:
        """The model's weighted ``loss_*`` terms and their unweighted values (:data:`MODEL_TERMS`),
        over the loss steps (after ``burn_in``)."""
        seq = self.infer(batch) if seq is None else seq
        obs, action, _, dt, reward = self._model_inputs(batch)
        n = self.burn_in
        mask = slice_mask(batch, self.tensor_keys.mask)[:, n:]
        terms = latent_elbo(self.model, seq, obs[:, n:], action[:, n:], reward[:, n:], mask,
                            None if dt is None else dt[:, n:])  # fmt: skip
        return {
            "loss_observation_reconstruction": terms["observation_nll"],
            "observation_nll": terms["observation_nll"].detach(),
            "loss_reward_reconstruction": terms["reward_nll"],
            "reward_nll": terms["reward_nll"].detach(),
            "loss_kl_latent": self.model_kl_weight * terms["kl"],
            "kl_latent": terms["kl"].detach(),
        }

    # ----------------------------------------------------------------- SAC
    def prepare(self, batch: TensorDictBase, *, actor: bool = True):
        """As :meth:`RecurrentSACLoss.prepare`, with the critic's contexts replaced by the model's
        detached latents ``z_t`` (and ``z_{t+1}`` for the targets); the model's terms in ``outputs``."""
        td_value, td_actor, outputs = super().prepare(batch, actor=actor)
        latent = self.reused_states()
        if latent is not None:  # the actor pass of a sequential update
            outputs["model"] = {}
        else:
            seq = self.infer(batch)
            latent = seq.latent.detach()
            outputs["model"] = self.model_terms(batch, seq)
            self.remember_states(batch, latent, actor=actor)
        key = self.critic_context_key
        for td in (td_value, td_actor):
            if td is not None:
                td.set(key, latent)
                td.set(("next", key), shift_left(latent))
        return td_value, td_actor, outputs

    def _kl_terms(self, outputs, *, actor: bool) -> dict[str, Tensor]:
        kl = super()._kl_terms(outputs, actor=actor)  # the one (shared) encoder's: the actor's
        return {"loss_kl_actor": kl["loss_kl_critic"], "kl_actor": kl["kl_critic"], **outputs["model"]}

    def pretrain_terms(self, batch: TensorDictBase) -> dict:
        """The model's terms (:meth:`model_terms`): a pre-training update's only ones
        (:class:`~torchrl_gruode.objectives.model_phases.ModelPhases`)."""
        return self.model_terms(batch)
