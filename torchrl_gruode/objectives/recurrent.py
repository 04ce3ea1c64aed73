"""What recurrent SAC and TD3 share: one encoder pass per slice, next-step contexts, KL terms.

TorchRL's ``SACLoss``/``TD3Loss`` see plain heads that read an observation and a
context key; :class:`RecurrentLossMixin` fills those keys from the encoders before
calling them. Per update and encoder there is **one** pass over the sampled
slices (plus a no-grad pass of the target copy when ``target_encoders=True``):

* the contexts of step ``t`` come from that pass; the contexts used in the
  target of step ``t`` are the pass's step ``t + 1`` of the same slice (the
  sampler draws slices one step longer than the training window for that);
* the critic contexts read by the actor loss are the critic pass's, detached;
* every slice starts from the encoder's initial state (zero by default), so no
  hidden state crosses a slice start or an episode reset.

Observations are stored once in the buffer (``Collector(compact_obs=True)``):
``("next", "observation")`` is rebuilt here by the same one-step shift. The
last step of a slice, and a last step whose episode was truncated, have no next
step in the slice: they are left out of the value loss (terminal steps stay in,
with no bootstrap). TorchRL's ``NextStateReconstructor`` does the same shift but
only on flat samples, hence the few lines here.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from torch import Tensor
from torchrl.objectives import ValueEstimators

from torchrl_gruode.modules.encoders import ContextEncoder, EncoderOutput
from torchrl_gruode.objectives.context_kl import ContextKLLoss

MASK_KEY = ("collector", "mask")


def shift_left(x: Tensor) -> Tensor:
    """``y[:, t] = x[:, t + 1]`` along the time dim (dim 1), zeros at the last step.

    Examples:
        >>> import torch
        >>> shift_left(torch.arange(3.0).view(1, 3, 1)).flatten().tolist()
        [1.0, 2.0, 0.0]
    """
    return torch.cat([x[:, 1:], torch.zeros_like(x[:, :1])], 1)


class RecurrentLossMixin:
    """Encoder bookkeeping mixed into TorchRL's SAC and TD3 losses.

    Subclasses call :meth:`_register_encoders` in ``__init__`` and use
    :meth:`_prepare` to turn a ``[B, T]`` batch of slices into the tensordicts
    TorchRL's loss methods read.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> loss = make_agent(3, 1, hidden_size=8).loss
        >>> isinstance(loss, RecurrentLossMixin), loss.shared_encoder, loss.target_encoders
        (True, False, True)
    """

    actor_context_key = "actor_context"
    critic_context_key = "critic_context"
    # what convert_to_functional registers (it checks the names against annotations)
    actor_encoder: ContextEncoder
    actor_encoder_params: TensorDictParams
    target_actor_encoder_params: TensorDictParams
    critic_encoder: ContextEncoder
    critic_encoder_params: TensorDictParams
    target_critic_encoder_params: TensorDictParams

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """All loss terms of a ``[slices, time]`` batch (see ``losses``)."""
        return self.losses(tensordict)

    def _register_encoders(
        self,
        actor_encoder: ContextEncoder,
        critic_encoder: ContextEncoder | None,
        *,
        target_actor_encoder: bool,
        target_encoders: bool,
        kl_weight: float,
        kl_prior: str,
        kl_reduction: str,
        burn_in: int,
        gamma: float,
        observation_key: str,
    ) -> None:
        if burn_in < 0:
            raise ValueError(f"burn_in must be >= 0, got burn_in={burn_in}")
        self.shared_encoder = critic_encoder is None or critic_encoder is actor_encoder
        self.target_encoders = bool(target_encoders)
        self.burn_in = int(burn_in)
        if self.shared_encoder:
            self.convert_to_functional(
                actor_encoder, "critic_encoder", create_target_params=self.target_encoders
            )
            self.__dict__["actor_encoder"] = actor_encoder
            self.use_target_actor_encoder = False
        else:
            self.use_target_actor_encoder = target_actor_encoder and self.target_encoders
            self.convert_to_functional(
                actor_encoder, "actor_encoder", create_target_params=self.use_target_actor_encoder
            )
            self.convert_to_functional(
                critic_encoder, "critic_encoder", create_target_params=self.target_encoders
            )
        self.kl_actor = ContextKLLoss(weight=kl_weight, prior=kl_prior, reduction=kl_reduction)
        self.kl_critic = ContextKLLoss(weight=kl_weight, prior=kl_prior, reduction=kl_reduction)
        self.kl_weight = float(kl_weight)
        self.observation_key = observation_key
        self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)  # one-step TD targets

    # --------------------------------------------------------------- passes
    def _encode(self, encoder: ContextEncoder, batch: TensorDictBase, valid: Tensor, params=None):
        """One pass of ``encoder`` (with ``params`` swapped in when given), after its burn-in."""
        if params is not None:
            with params.to_module(encoder):
                return self._encode(encoder, batch, valid)
        state = None
        if self.burn_in and encoder.is_recurrent:
            with torch.no_grad():
                state = encoder.encode(batch[:, : self.burn_in], valid=valid[:, : self.burn_in]).final_state
        n = self.burn_in
        return encoder.encode(batch[:, n:], initial_state=state, valid=valid[:, n:])

    def _prepare(self, batch: TensorDictBase, *, actor: bool = True):
        """Encoder passes and the tensordicts for the value and actor losses.

        Returns:
            ``(td_value, td_actor, outputs)`` where ``td_actor`` is None when
            ``actor`` is False and ``outputs`` maps ``"actor"``/``"critic"`` to
            the :class:`EncoderOutput` of the passes with gradients.
        """
        if batch.ndim != 2:
            raise ValueError(
                "recurrent losses expect [slices, time] batches (SliceSampler with "
                f"output_layout='batch_time'); got batch_size={list(batch.shape)}"
            )
        mask = batch.get(MASK_KEY, None)
        if mask is None:
            mask = torch.ones(batch.shape, dtype=torch.bool, device=batch.device)
        mask = mask.reshape(batch.shape)
        actor_enc, critic_enc = self.actor_encoder, self.critic_encoder

        critic_out = self._encode(critic_enc, batch, mask)
        if self.shared_encoder:
            actor_out = critic_out if actor else None
        elif actor:
            actor_out = self._encode(actor_enc, batch, mask)
        else:
            actor_out = None
        with torch.no_grad():
            if self.use_target_actor_encoder:
                actor_next = self._encode(actor_enc, batch, mask, self.target_actor_encoder_params)
            elif actor_out is not None:
                actor_next = actor_out
            else:
                actor_next = self._encode(actor_enc, batch, mask)
            if self.target_encoders:
                critic_next = self._encode(critic_enc, batch, mask, self.target_critic_encoder_params)
            else:
                critic_next = critic_out
            next_actor_ctx = shift_left(actor_next.features.detach())
            next_critic_ctx = shift_left(critic_next.features.detach())

        batch = batch[:, self.burn_in :]
        mask = mask[:, self.burn_in :]
        td = self._loss_td(batch, critic_out, next_actor_ctx, next_critic_ctx)
        td_value = td.copy().set(MASK_KEY, self._value_mask(batch, mask))
        td_actor = None
        if actor:
            td_actor = td.copy()
            td_actor.set(self.actor_context_key, actor_out.features)
            td_actor.set(self.critic_context_key, critic_out.features.detach())
            td_actor.set(MASK_KEY, mask)
        outputs = {"critic": critic_out, "actor": actor_out, "mask": mask, "is_init": batch.get("is_init")}
        return td_value, td_actor, outputs

    def _loss_td(self, batch, critic_out: EncoderOutput, next_actor_ctx, next_critic_ctx):
        keys = self.tensor_keys
        obs_key = self.observation_key
        obs = batch.get(obs_key)
        next_td = TensorDict(
            {
                obs_key: shift_left(obs),
                keys.reward: batch.get(("next", keys.reward)),
                keys.done: batch.get(("next", keys.done)),
                keys.terminated: batch.get(("next", keys.terminated)),
                self.actor_context_key: next_actor_ctx,
                self.critic_context_key: next_critic_ctx,
            },
            batch_size=batch.shape,
        )
        return TensorDict(
            {
                obs_key: obs,
                keys.action: batch.get(keys.action),
                self.critic_context_key: critic_out.features,
                "next": next_td,
            },
            batch_size=batch.shape,
        )

    def _value_mask(self, batch: TensorDictBase, mask: Tensor) -> Tensor:
        """Steps with a next step inside the slice, or terminal ones (no bootstrap)."""
        next_valid = shift_left(mask.unsqueeze(-1)).squeeze(-1)
        next_init = shift_left(batch.get("is_init").reshape(*mask.shape, 1)).squeeze(-1)
        terminated = batch.get(("next", self.tensor_keys.terminated)).reshape(mask.shape)
        return mask & ((next_valid & ~next_init) | terminated)

    def _kl_terms(self, outputs, *, actor: bool) -> dict[str, Tensor]:
        out = {}
        pairs = [("critic", self.kl_critic)]
        if actor and not self.shared_encoder:
            pairs.append(("actor", self.kl_actor))
        for name, kl in pairs:
            enc_out = outputs[name]
            td = TensorDict(
                {
                    kl.tensor_keys.loc: enc_out.loc,
                    kl.tensor_keys.scale: enc_out.scale,
                    "is_init": outputs["is_init"],
                    MASK_KEY: outputs["mask"],
                },
                batch_size=outputs["mask"].shape,
            )
            terms = kl(td)
            out[f"loss_kl_{name}"] = terms["loss_kl_context"]
            out[f"kl_{name}"] = terms["kl_context"]
        return out
