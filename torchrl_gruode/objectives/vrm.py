"""VRM (Han, Doya & Tani 2019): the variational recurrent models' ELBO, and SAC on their states.

**The ELBO** of one model (:class:`~torchrl_gruode.modules.vrm_model.VariationalRNN`) on a
``[slices, time]`` window, ``x_t = concat(o_t, r_t)``:

``sum_t E_q[log p(x_t | d_{t-1}, z_t)] - model_kl_weight * sum_t KL(q(z_t | d_{t-1}, a_{t-1}, x_t)
|| p(z_t | d_{t-1}, a_{t-1}))``

with the decoder's diagonal-Gaussian log-likelihood in closed form (reported apart for
the observation's dimensions and the reward's), the KL of the two diagonal Gaussians in
closed form, one reparameterised sample of ``z_t`` per step, padded steps left out, the
sums over the steps of a window averaged over windows (the true ELBO per window). VRM's
code averages over dimensions and steps instead, which weighs the summed KL by
``(observation_size + 1) / latent_size``; :class:`~torchrl_gruode.algorithms.VRM` passes
that ratio as ``model_kl_weight`` by default.

**The two models.** For its first ``pretrain_updates`` updates the loss returns the
*first-impression* model's ELBO only (VRM trains that model on the data of its random
phase, then keeps it fixed); from then on it returns the *keep-learning* model's ELBO and
SAC's terms, and the first-impression model runs without gradients: its parameters get
no gradient, so the optimiser leaves them as they are. The count is a buffer of the loss
(``model_updates``), saved with it.

**SAC** (TorchRL's ``SACLoss`` terms through
:class:`~torchrl_gruode.objectives.RecurrentSACLoss`): actor and critic read the
observation ``o_t`` and ``concat(d^fim_t, d^klm_t, r_t)``: the two models' recurrent states
after reading step ``t``, **detached**, so the RL losses give the models no gradient and the
ELBO reaches neither head (it does not read them), and ``r_t``, the reward received on
arriving at ``o_t`` (the step's ``prev_reward``), as VRM's code's heads (``vrdm.py``,
``include_obs``: ``x_t = (o_t, r_t)`` beside the states); without the encoder's
``heads_read_reward``, the two states only. The target of step ``t`` reads the states of step
``t + 1`` of the same pass (the models have no target copies), the next observation and, with
``heads_read_reward``, the ``prev_reward`` of step ``t + 1`` (the ``r_{t+1}`` of VRM's code's
``SP``: the step's own reward as the policy reads it, also where ``make_env(prev_reward=
"unscaled")`` feeds the per-step reward while the TD target learns the surrogate); a window's
last step has no next one and stays out of the critic loss
(:meth:`~torchrl_gruode.modules.vrm_model.VRMEncoder.head_context` builds both).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor, nn

from torchrl_gruode import keys
from torchrl_gruode.modules.encoders import EncoderOutput
from torchrl_gruode.modules.vrm_model import VRMEncoder, VRNNOutput
from torchrl_gruode.objectives.context_kl import gaussian_kl
from torchrl_gruode.objectives.model_phases import ModelPhases
from torchrl_gruode.objectives.recurrent import (
    next_step_mask,
    shift_left,
    slice_mask,
    value_terminated,
)
from torchrl_gruode.objectives.sac import RecurrentSACLoss
from torchrl_gruode.objectives.slac import gaussian_log_likelihood

__all__ = ["MODEL_TERMS", "VRMLoss", "vrnn_elbo"]

#: The trained model's loss terms (``loss_*``) and their unweighted logged values.
MODEL_TERMS = (
    "loss_observation_reconstruction", "observation_nll",
    "loss_reward_reconstruction", "reward_nll",
    "loss_kl_latent", "kl_latent",
)  # fmt: skip


def vrnn_elbo(out: VRNNOutput, x: Tensor, mask: Tensor, *, observation_size: int) -> dict[str, Tensor]:
    """The ELBO's terms of one model's pass, each summed over a window's steps and averaged over windows.

    Args:
        out: :meth:`~torchrl_gruode.modules.vrm_model.VariationalRNN.scan`'s output on ``x``.
        x: ``[B, T, observation_size + 1]``, ``concat(o_t, r_t)``.
        mask: ``[B, T]`` real (not padded) steps.

    Keyword Args:
        observation_size: the observation's share of ``x`` (the rest is the reward).

    Returns:
        ``{"observation_nll", "reward_nll", "kl"}``: ``-sum_t log p(o_t | .)``,
        ``-sum_t log p(r_t | .)`` (the decoder's Gaussian over ``x`` split by dimension)
        and ``sum_t KL(q_t || p_t)``.

    Examples:
        >>> from torchrl_gruode.modules.vrm_model import VariationalRNN
        >>> model = VariationalRNN(3, 1, latent_size=2, rnn_size=4, layers=(8,), decoder_layers=(8,))
        >>> x, a = torch.randn(2, 5, 3), torch.randn(2, 5, 1)
        >>> out = model.scan(x, a, torch.zeros(2, 5, 1, dtype=torch.bool))
        >>> terms = vrnn_elbo(out, x, torch.ones(2, 5, dtype=torch.bool), observation_size=2)
        >>> sorted(terms), bool(terms["kl"] >= 0)
        (['kl', 'observation_nll', 'reward_nll'], True)
    """
    n = mask.shape[0]
    zero = torch.zeros((), device=mask.device, dtype=x.dtype)
    o = slice(0, observation_size)
    r = slice(observation_size, None)
    obs_ll = gaussian_log_likelihood(x[..., o], out.decoder_loc[..., o], out.decoder_scale[..., o])
    rew_ll = gaussian_log_likelihood(x[..., r], out.decoder_loc[..., r], out.decoder_scale[..., r])
    kl = gaussian_kl(out.posterior_loc, out.posterior_scale, out.prior_loc, out.prior_scale)
    return {
        "observation_nll": -torch.where(mask, obs_ll, zero).sum() / n,
        "reward_nll": -torch.where(mask, rew_ll, zero).sum() / n,
        "kl": torch.where(mask, kl, zero).sum() / n,
    }


class VRMLoss(ModelPhases, RecurrentSACLoss):
    """SAC on VRM's two models' states, plus the trained model's ELBO (see the module's docstring).

    Args:
        actor_network: the SAC actor head on ``(observation, concat(d^fim, d^klm[, r]))``.
        qvalue_network: the Q head on ``(observation, action, concat(d^fim, d^klm[, r]))``
            (``r``: with the encoder's ``heads_read_reward``).
        encoder: the :class:`~torchrl_gruode.modules.vrm_model.VRMEncoder` (the loss's one encoder).

    Keyword Args:
        model_kl_weight: the weight of the ELBO's KL term (1: the ELBO).
        pretrain_updates: the first updates train the first-impression model only; then it is
            frozen, and the keep-learning model and SAC train.
        others: as :class:`~torchrl_gruode.objectives.RecurrentSACLoss` (``action_spec``,
            ``gamma``, ``alpha_init``, ``burn_in``: steps that only warm the models' states);
            its context-KL options do not apply (the models' KL is the ELBO's) and there is
            no ``target_encoders`` (the models have no target copies).

    Output terms: SAC's (``loss_qvalue``, ``loss_actor``, ``loss_alpha``, ...) after
    pre-training, the trained model's :data:`MODEL_TERMS`, and ``model_updates`` (the updates
    so far, including this one).

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> agent = make_agent(3, 1, algo="vrm", latent_size=2, rnn_size=4, model_layers=(8,),
        ...                    decoder_layers=(8,), num_cells=(8,))
        >>> loss = agent.loss
        >>> type(loss).__name__, loss.shared_encoder, loss.pretraining
        ('VRMLoss', True, True)
        >>> loss.out_keys[-6:] == list(MODEL_TERMS)
        True
    """

    @dataclass
    class _AcceptedKeys(RecurrentSACLoss._AcceptedKeys):
        """The recurrent SAC keys (the models read their own keys: the encoder's)."""

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        actor_network,
        qvalue_network,
        encoder: VRMEncoder,
        *,
        model_kl_weight: float = 1.0,
        pretrain_updates: int = 0,
        **sac_options,
    ):
        if not isinstance(encoder, VRMEncoder):
            raise TypeError(f"VRMLoss needs a VRMEncoder, got {type(encoder).__name__}")
        if sac_options.pop("target_encoders", False):
            raise ValueError("VRM's models have no target copies: pass target_encoders=False")
        super().__init__(actor_network, qvalue_network, encoder, None, target_encoders=False,
                         **sac_options)  # fmt: skip
        self.model_kl_weight = float(model_kl_weight)
        self.init_model_phases(pretrain_updates)

    @property
    def encoder(self) -> VRMEncoder:
        """The models' encoder."""
        return self.actor_encoder

    @property
    def out_keys(self) -> list[str]:
        """SAC's terms and :data:`MODEL_TERMS`."""
        selected = self.__dict__.get("_out_keys")
        if selected is not None:
            return selected
        return [*self._terms, *MODEL_TERMS]

    @out_keys.setter
    def out_keys(self, values) -> None:
        self._out_keys = values

    def model_parameters(self) -> list[nn.Parameter]:
        """Both models' parameters (the optimiser's ``model`` group)."""
        return [p for model in self.encoder.models for p in model.parameters()]

    # ------------------------------------------------------------ the models
    def model_terms(self, batch: TensorDictBase, model: str, out: VRNNOutput | None = None) -> dict[str, Tensor]:
        """``model``'s weighted ELBO terms and their unweighted values (:data:`MODEL_TERMS`)
        on a ``[slices, time]`` batch (``out``: its pass, if already made)."""
        enc = self.encoder
        if out is None:
            out = enc.encode_model(model, batch, burn_in=self.burn_in)
        batch = batch[:, self.burn_in :]
        x = enc.model_inputs(batch)[0]
        terms = vrnn_elbo(out, x, slice_mask(batch, self.tensor_keys.mask), observation_size=enc.observation_size)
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
        """Both models' passes (the first-impression one without gradients) and the tensordicts
        of TorchRL's value and actor losses, on the detached states and, with the encoder's
        ``heads_read_reward``, ``r_t`` (``prev_reward``; the target's step: the next step's);
        ``outputs["model"]`` holds the keep-learning model's ELBO terms.

        Examples:
            >>> from tensordict import TensorDict
            >>> from torchrl_gruode.agents import make_agent
            >>> agent = make_agent(2, 1, algo="vrm", latent_size=2, rnn_size=3, model_layers=(4,),
            ...                    decoder_layers=(4,), num_cells=(4,))
            >>> b, t = 2, 4
            >>> batch = TensorDict({
            ...     "observation": torch.zeros(b, t, 2), "prev_action": torch.zeros(b, t, 1),
            ...     "prev_reward": torch.arange(t * 1.0).expand(b, t).unsqueeze(-1),
            ...     "is_init": torch.zeros(b, t, 1, dtype=torch.bool),
            ...     "action": torch.zeros(b, t, 1), ("next", "reward"): torch.full((b, t, 1), -1.0),
            ...     ("next", "done"): torch.zeros(b, t, 1, dtype=torch.bool),
            ...     ("next", "terminated"): torch.zeros(b, t, 1, dtype=torch.bool)}, [b, t])
            >>> td_value, td_actor, _ = agent.loss.prepare(batch)
            >>> td_value["critic_context"].shape[-1], td_value["critic_context"][0, 1, -1].item()
            (7, 1.0)
            >>> td_value["next", "critic_context"][0, 1, -1].item()  # the target's r_{t+1}: step 2's prev_reward
            2.0
        """
        k = self.tensor_keys
        mask = slice_mask(batch, k.mask)
        missing = [key for key in self.in_keys if key != k.mask and batch.get(key, None) is None]
        if missing:
            raise KeyError(f"VRMLoss reads {missing}, which the batch lacks (all it reads: loss.in_keys)")
        states, model = self.reused_states(), {}
        if states is None:  # else the actor pass of a sequential update reuses them
            with torch.no_grad():  # frozen after pre-training
                first = self.encoder.encode_model("first_impression", batch, burn_in=self.burn_in)
            keep = self.encoder.encode_model("keep_learning", batch, burn_in=self.burn_in)
            states = torch.cat([first.state, keep.state], -1).detach()  # no RL gradient reaches a model
            model = self.model_terms(batch, "keep_learning", keep)
            self.remember_states(batch, states, actor=actor)
        batch_t = batch[:, self.burn_in :]
        mask = mask[:, self.burn_in :]
        enc = self.encoder  # the heads' input: the states and, with heads_read_reward, r_t
        context = enc.head_context(states, batch_t.get(enc.prev_reward_key))
        # the next step's r is its prev_reward, as the acting policy reads it (with
        # prev_reward="unscaled" on the irregular tasks not the TD target's surrogate reward);
        # a window's last step has no next one: next_step_mask leaves it out (or it is terminal)
        next_context = enc.head_context(shift_left(states), shift_left(batch_t.get(enc.prev_reward_key)))
        encoded = EncoderOutput(context, torch.ones_like(context), context, ())
        td = self._loss_td(batch_t, encoded, next_context, next_context)
        is_init = batch_t.get(k.is_init)
        td_value = td.copy().set(keys.MASK, next_step_mask(mask, is_init, value_terminated(batch_t, ("next", k.terminated))))
        td_actor = None
        if actor:
            td_actor = td.copy()
            td_actor.set(self.actor_context_key, context)
            td_actor.set(self.critic_context_key, context)
            td_actor.set(keys.MASK, mask)
        outputs = {"mask": mask, "is_init": is_init, "model": model}
        return td_value, td_actor, outputs

    def _kl_terms(self, outputs, *, actor: bool) -> dict[str, Tensor]:
        return outputs["model"]  # the models' KL is the ELBO's (no context KL)

    def pretrain_terms(self, batch: TensorDictBase) -> dict:
        """The first-impression model's ELBO terms: a pre-training update's only ones
        (:class:`~torchrl_gruode.objectives.model_phases.ModelPhases`)."""
        return self.model_terms(batch, "first_impression")

    @property
    def in_keys(self) -> list[NestedKey]:
        """What a batch must hold: the models' inputs (the observation, the previous action and
        reward, ``is_init``, ``dt`` on irregular tasks), the action, the next reward and done
        flags, the mask."""
        return super().in_keys
