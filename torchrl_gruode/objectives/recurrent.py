"""The recurrent plumbing any TD loss on ``[slices, time]`` batches uses: one encoder pass per
window, next-step contexts by shifting, masks.

TorchRL's ``SACLoss``/``TD3Loss`` see plain heads that read an observation and a
context key; :class:`RecurrentLossMixin` fills those keys from the encoders before
calling them. Per update and encoder there is **one** pass over the sampled
slices (:func:`encode_window`; plus a no-grad pass of the target copy when
``target_encoders=True``):

* the contexts of step ``t`` come from that pass; the contexts used in the
  target of step ``t`` are the pass's step ``t + 1`` of the same slice
  (:func:`shift_left`; the sampler draws slices one step longer than the training
  window for that);
* the critic contexts read by the actor loss are the critic pass's, detached;
* every slice starts from the encoder's initial state (zero by default), so no
  hidden state crosses a slice start or an episode reset.

Observations are stored once in the buffer (``Collector(compact_obs=True)``):
``("next", "observation")`` is rebuilt here by the same one-step shift. The
last step of a slice, and a last step whose episode was truncated, have no next
step in the slice: they are left out of the value loss (:func:`next_step_mask`;
terminal steps stay in, with no bootstrap). TorchRL's ``NextStateReconstructor``
does the same shift but only on flat samples, hence the few lines here.

The target estimator is each loss's choice (SAC and TD3 take one-step TD targets,
:class:`~torchrl_gruode.objectives.RecurrentSACLoss`); the mixin builds none.
The losses report their true ``in_keys`` (what they read from a batch: the
encoders' inputs, the action, the next reward and done flags, the mask), and
``set_keys`` renames those (TorchRL's ``_AcceptedKeys``, extended by
:class:`RecurrentKeys`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.utils import NestedKey
from torch import Tensor

from torchrl_gruode import keys
from torchrl_gruode.modules.encoders import ContextEncoder, EncoderOutput
from torchrl_gruode.objectives.context_kl import ContextKLLoss

__all__ = [
    "ACTOR_CONTEXT",
    "CRITIC_CONTEXT",
    "MASK_KEY",
    "RecurrentKeys",
    "RecurrentLossMixin",
    "encode_window",
    "next_step_mask",
    "shift_left",
    "slice_mask",
    "value_terminated",
]

MASK_KEY = keys.MASK
#: The keys the heads read the actor's and the critic's contexts from.
ACTOR_CONTEXT = "actor_context"
CRITIC_CONTEXT = "critic_context"


def shift_left(x: Tensor) -> Tensor:
    """``y[:, t] = x[:, t + 1]`` along the time dim (dim 1), zeros at the last step.

    Examples:
        >>> import torch
        >>> shift_left(torch.arange(3.0).view(1, 3, 1)).flatten().tolist()
        [1.0, 2.0, 0.0]
    """
    return torch.cat([x[:, 1:], torch.zeros_like(x[:, :1])], 1)


def slice_mask(batch: TensorDictBase, mask_key: NestedKey = keys.MASK) -> Tensor:
    """The ``[slices, time]`` bool mask of real (not padded) steps; all True when absent.

    Raises:
        ValueError: ``batch`` is not ``[slices, time]``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> slice_mask(TensorDict({}, [2, 3])).all().item()
        True
        >>> slice_mask(TensorDict({}, [6]))
        Traceback (most recent call last):
        ...
        ValueError: recurrent losses expect [slices, time] batches (SliceSampler with output_layout='batch_time'); got batch_size=[6]
    """
    if batch.ndim != 2:
        raise ValueError(
            "recurrent losses expect [slices, time] batches (SliceSampler with "
            f"output_layout='batch_time'); got batch_size={list(batch.shape)}"
        )
    mask = batch.get(mask_key, None)
    if mask is None:
        return torch.ones(batch.shape, dtype=torch.bool, device=batch.device)
    return mask.reshape(batch.shape)


def encode_window(
    encoder: ContextEncoder,
    batch: TensorDictBase,
    valid: Tensor,
    *,
    burn_in: int = 0,
    params: TensorDictParams | None = None,
) -> EncoderOutput:
    """One pass of ``encoder`` over a ``[slices, time]`` window, after ``burn_in`` steps.

    The first ``burn_in`` steps only warm the state (no gradient); the output covers
    the remaining ``time - burn_in`` steps. ``params`` (e.g. a target copy) are
    swapped into the encoder for the pass.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> enc = ContextEncoder(2, 1, core="gru", hidden_size=4, context_size=2)
        >>> td = TensorDict({"observation": torch.randn(3, 5, 2), "prev_action": torch.zeros(3, 5, 1),
        ...                  "prev_reward": torch.zeros(3, 5, 1),
        ...                  "is_init": torch.zeros(3, 5, 1, dtype=torch.bool)}, [3, 5])
        >>> out = encode_window(enc, td, slice_mask(td), burn_in=2)
        >>> out.features.shape
        torch.Size([3, 3, 4])
    """
    if params is not None:
        with params.to_module(encoder):
            return encode_window(encoder, batch, valid, burn_in=burn_in)
    state = None
    if burn_in and encoder.is_recurrent:
        with torch.no_grad():
            state = encoder.encode(batch[:, :burn_in], valid=valid[:, :burn_in]).final_state
    return encoder.encode(batch[:, burn_in:], initial_state=state, valid=valid[:, burn_in:])


def next_step_mask(mask: Tensor, is_init: Tensor, terminated: Tensor) -> Tensor:
    """Steps whose one-step target exists: a real next step in the same episode, or terminal.

    Args:
        mask: ``[B, T]`` real steps.
        is_init: episode starts, ``[B, T]`` or ``[B, T, 1]``.
        terminated: ``("next", "terminated")``, same shapes.

    Examples:
        >>> import torch
        >>> mask = torch.tensor([[True, True, True, False]])
        >>> is_init = torch.tensor([[True, False, True, False]])
        >>> terminated = torch.tensor([[False, True, False, False]])
        >>> next_step_mask(mask, is_init, terminated).tolist()  # 1 terminal; 2's next is padding
        [[True, True, False, False]]
    """
    next_valid = shift_left(mask.unsqueeze(-1)).squeeze(-1)
    next_init = shift_left(is_init.reshape(*mask.shape, 1)).squeeze(-1)
    return mask & ((next_valid & ~next_init) | terminated.reshape(mask.shape))


def value_terminated(batch: TensorDictBase, terminated_key: NestedKey = ("next", keys.TERMINATED)) -> Tensor:
    """The steps whose value target does not bootstrap: ``("next", "terminated")``, and, where
    the batch holds :data:`~torchrl_gruode.keys.GOAL_REACHED` (the point robots), the steps
    that reached the goal, whose episode goes on (the code the paper runs: pomdp-baselines'
    ``term = is_goal_state()`` for its meta tasks, after VariBAD). The flag is stored at the
    root with the observation it reached, so step ``t``'s is read at ``t + 1``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> false = torch.zeros(1, 4, 1, dtype=torch.bool)
        >>> goal = torch.tensor([[False, False, True, False]]).unsqueeze(-1)  # step 1 reached it
        >>> td = TensorDict({"goal_reached": goal, "next": {"terminated": false}}, [1, 4])
        >>> value_terminated(td).flatten().tolist()
        [False, True, False, False]
        >>> value_terminated(td.exclude("goal_reached")).flatten().tolist()
        [False, False, False, False]
    """
    terminated = batch.get(terminated_key)
    goal = batch.get(keys.GOAL_REACHED, None)
    if goal is None:
        return terminated
    return terminated | shift_left(goal.reshape(terminated.shape).bool())


@dataclass
class RecurrentKeys:
    """The batch keys the recurrent plumbing reads besides TorchRL's (``loss.set_keys(...)``).

    Mixed into each recurrent loss's ``_AcceptedKeys`` with TorchRL's own (``action``,
    ``reward``, ``done``, ``terminated``, ...). Renaming a key here renames what the
    loss reads from the batch; the encoders read their own keys (build them with the
    same names).

    Attributes:
        observation: the observation (the heads' input; its next step is the shift).
        is_init: episode (or slice) starts.
        mask: real (not padded) steps.

    Examples:
        >>> RecurrentKeys()
        RecurrentKeys(observation='observation', is_init='is_init', mask=('collector', 'mask'))
        >>> from torchrl_gruode.agents import make_agent
        >>> loss = make_agent(3, 1, hidden_size=8).loss
        >>> loss.tensor_keys.mask
        ('collector', 'mask')
        >>> loss.set_keys(mask="valid")  # the loss now reads the mask from "valid"
        >>> loss.tensor_keys.mask
        'valid'
    """

    observation: NestedKey = keys.OBSERVATION
    is_init: NestedKey = keys.IS_INIT
    mask: NestedKey = keys.MASK


def _unique(items) -> list:
    out = []
    for item in items:
        if item not in out:
            out.append(item)
    return out


class RecurrentLossMixin:
    """Encoder bookkeeping mixed into TorchRL's SAC and TD3 losses.

    Subclasses call :meth:`_register_encoders` in ``__init__`` (then build their
    value estimator) and use :meth:`prepare` to turn a ``[B, T]`` batch of slices
    into the tensordicts TorchRL's loss methods read. ``in_keys`` lists what the
    loss reads from a batch, ``out_keys`` what :meth:`losses` returns.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> loss = make_agent(3, 1, hidden_size=8).loss
        >>> isinstance(loss, RecurrentLossMixin), loss.shared_encoder, loss.target_encoders
        (True, False, True)
        >>> loss.in_keys[:5]
        ['observation', 'prev_action', 'prev_reward', 'is_init', 'action']
    """

    actor_context_key = ACTOR_CONTEXT
    critic_context_key = CRITIC_CONTEXT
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

    # ------------------------------------------------------------------ keys
    @property
    def encoders(self) -> list[ContextEncoder]:
        """The distinct encoders (one when shared)."""
        if self.shared_encoder:
            return [self.actor_encoder]
        return [self.actor_encoder, self.critic_encoder]

    @property
    def in_keys(self) -> list[NestedKey]:
        """What the loss reads from a batch: the encoders' inputs (their stored states with
        ``initial_state="stored"``), the action, the next reward and done flags, the mask."""
        k = self.tensor_keys
        inputs = []
        for enc in self.encoders:
            state = set(enc.state_keys) if enc.initial_state != "stored" else set()
            inputs += [key for key in enc.in_keys if key not in state]
        return _unique(
            [*inputs, k.observation, k.is_init, k.action,
             ("next", k.reward), ("next", k.done), ("next", k.terminated), k.mask]
        )  # fmt: skip

    def _set_in_keys(self) -> None:
        """TorchRL's hook to cache ``in_keys``: they are computed from the keys and encoders."""

    @property
    def out_keys(self) -> list[str]:
        """What :meth:`losses` returns with the actor terms (``loss_*`` and logged values)."""
        selected = self.__dict__.get("_out_keys")
        if selected is not None:  # TorchRL's select_out_keys
            return selected
        names = ["critic"] if self.shared_encoder else ["critic", "actor"]
        return [*self._terms, *(f"{p}_{n}" for n in names for p in ("loss_kl", "kl"))]

    @out_keys.setter
    def out_keys(self, values) -> None:
        self._out_keys = values

    # --------------------------------------------------------------- set-up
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
        observation_key: NestedKey,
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
        self.observation_key = observation_key  # what the heads read

    # --------------------------------------------------------------- passes
    def _encode(self, encoder: ContextEncoder, batch: TensorDictBase, valid: Tensor, params=None):
        return encode_window(encoder, batch, valid, burn_in=self.burn_in, params=params)

    def _checked_mask(self, batch: TensorDictBase) -> Tensor:
        """The batch's mask of real steps, after checking it holds every key the loss reads."""
        k = self.tensor_keys
        mask = slice_mask(batch, k.mask)
        missing = [key for key in self.in_keys if key != k.mask and batch.get(key, None) is None]
        if missing:
            raise KeyError(
                f"{type(self).__name__} reads {missing}, which the batch lacks (all it reads: "
                f"loss.in_keys; rename with loss.set_keys)"
            )
        return mask

    @property
    def supports_actor_pass(self) -> bool:
        """Whether :meth:`prepare_actor` (``losses(batch, critic=False)``: the actor-side terms
        alone, the second pass of ``Updater(sequential=True)``) applies: True unless a
        subclass replaces :meth:`prepare` (its passes may need more than the actor's)."""
        return type(self).prepare is RecurrentLossMixin.prepare

    def prepare(self, batch: TensorDictBase, *, actor: bool = True):
        """Encoder passes and the tensordicts for the value and actor losses.

        Returns:
            ``(td_value, td_actor, outputs)`` where ``td_actor`` is None when
            ``actor`` is False and ``outputs`` maps ``"actor"``/``"critic"`` to
            the :class:`EncoderOutput` of the passes with gradients (and ``"mask"``,
            ``"is_init"`` to the trained steps').
        """
        k = self.tensor_keys
        mask = self._checked_mask(batch)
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
        is_init = batch.get(k.is_init)
        td = self._loss_td(batch, critic_out, next_actor_ctx, next_critic_ctx)
        value_mask = next_step_mask(mask, is_init, value_terminated(batch, ("next", k.terminated)))
        td_value = td.copy().set(keys.MASK, value_mask)
        td_actor = self._actor_td(batch, actor_out, critic_out, mask) if actor else None
        outputs = {"critic": critic_out, "actor": actor_out, "mask": mask, "is_init": is_init}
        return td_value, td_actor, outputs

    def prepare_actor(self, batch: TensorDictBase):
        """The actor loss's inputs alone, as the actor pass of ``Updater(sequential=True)``
        needs them (``losses(batch, critic=False)``): the actor's pass with gradients, the
        critic's without (the actor loss reads its contexts detached; with a shared encoder
        it is the actor's pass), no target passes, no value tensordict.

        Returns:
            ``(td_actor, outputs)``, as :meth:`prepare`'s.

        Raises:
            NotImplementedError: the loss replaces :meth:`prepare` (``supports_actor_pass``
                is False), so its actor terms may need more than these passes.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> from torchrl_gruode.agents import make_agent
            >>> loss = make_agent(3, 1, encoder="gru", hidden_size=8).loss
            >>> z = lambda dtype=torch.float32: torch.zeros(4, 5, 1, dtype=dtype)
            >>> batch = TensorDict({"observation": torch.randn(4, 5, 3), "prev_action": z(),
            ...     "prev_reward": z(), "is_init": z(torch.bool), "action": z(), "next": {"reward": z(),
            ...     "done": z(torch.bool), "terminated": z(torch.bool)}}, [4, 5])
            >>> td_actor, outputs = loss.prepare_actor(batch)
            >>> list(td_actor.keys()), outputs["critic"].features.requires_grad
            (['observation', 'action', 'actor_context', 'critic_context', 'collector'], False)
        """
        if not self.supports_actor_pass:
            raise NotImplementedError(
                f"{type(self).__name__} replaces prepare(), so its actor-side terms need its "
                "own passes: call losses(batch, actor=True) (critic=True)"
            )
        mask = self._checked_mask(batch)
        if self.shared_encoder:
            critic_out = actor_out = self._encode(self.actor_encoder, batch, mask)
        else:
            actor_out = self._encode(self.actor_encoder, batch, mask)
            with torch.no_grad():
                critic_out = self._encode(self.critic_encoder, batch, mask)
        batch = batch[:, self.burn_in :]
        mask = mask[:, self.burn_in :]
        outputs = {
            "critic": critic_out, "actor": actor_out, "mask": mask,
            "is_init": batch.get(self.tensor_keys.is_init),
        }  # fmt: skip
        return self._actor_td(batch, actor_out, critic_out, mask), outputs

    def _actor_td(self, batch, actor_out: EncoderOutput, critic_out: EncoderOutput, mask: Tensor):
        """The tensordict the actor losses read: the observation, the action, the actor's
        context and the critic's (detached), the mask of real steps."""
        k = self.tensor_keys
        return TensorDict(
            {
                self.observation_key: batch.get(k.observation),
                k.action: batch.get(k.action),
                self.actor_context_key: actor_out.features,
                self.critic_context_key: critic_out.features.detach(),
                keys.MASK: mask,
            },
            batch_size=batch.shape,
        )

    def _passes(self, batch: TensorDictBase, *, actor: bool, critic: bool):
        """:meth:`prepare` (``critic``) or :meth:`prepare_actor` (the actor pass alone), as
        ``(td_value, td_actor, outputs)``; ``td_value`` is None for the actor pass."""
        if critic:
            return self.prepare(batch, actor=actor)
        if not actor:
            raise ValueError("losses needs actor=True or critic=True (no terms to compute)")
        return (None, *self.prepare_actor(batch))

    def _context_kl(self, outputs, *, actor: bool, critic: bool) -> dict[str, Tensor]:
        """The KL terms of the passes: :meth:`_kl_terms` (a subclass's, for its whole pass),
        or the actor's alone for the actor pass (only the base losses have one)."""
        if critic:
            return self._kl_terms(outputs, actor=actor)
        return RecurrentLossMixin._kl_terms(self, outputs, actor=True, critic=False)

    def _loss_td(self, batch, critic_out: EncoderOutput, next_actor_ctx, next_critic_ctx):
        """The tensordict TorchRL's loss methods read (TorchRL's keys; the mask at ``keys.MASK``,
        where its masked reductions look)."""
        k = self.tensor_keys
        head_obs = self.observation_key
        obs = batch.get(k.observation)
        next_td = TensorDict(
            {
                head_obs: shift_left(obs),
                k.reward: batch.get(("next", k.reward)),
                k.done: batch.get(("next", k.done)),
                k.terminated: value_terminated(batch, ("next", k.terminated)),
                self.actor_context_key: next_actor_ctx,
                self.critic_context_key: next_critic_ctx,
            },
            batch_size=batch.shape,
        )
        return TensorDict(
            {
                head_obs: obs,
                k.action: batch.get(k.action),
                self.critic_context_key: critic_out.features,
                "next": next_td,
            },
            batch_size=batch.shape,
        )

    def _kl_terms(self, outputs, *, actor: bool, critic: bool = True) -> dict[str, Tensor]:
        out = {}
        pairs = [("critic", self.kl_critic)] if critic else []
        if actor and not self.shared_encoder:
            pairs.append(("actor", self.kl_actor))
        for name, kl in pairs:
            enc_out = outputs[name]
            kl_keys = kl.tensor_keys
            td = TensorDict(
                {
                    kl_keys.loc: enc_out.loc,
                    kl_keys.scale: enc_out.scale,
                    kl_keys.is_init: outputs["is_init"],
                    kl_keys.mask: outputs["mask"],
                },
                batch_size=outputs["mask"].shape,
            )
            terms = kl(td)
            out[f"loss_kl_{name}"] = terms["loss_kl_context"]
            out[f"kl_{name}"] = terms["kl_context"]
        return out
