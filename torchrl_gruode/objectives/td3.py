"""Recurrent TD3: TorchRL's ``TD3Loss`` with context encoders and the context KL."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import TensorSpec
from torchrl.objectives import TD3Loss, ValueEstimators

from torchrl_gruode import keys
from torchrl_gruode.modules.encoders import ContextEncoder
from torchrl_gruode.objectives.recurrent import RecurrentKeys, RecurrentLossMixin
from torchrl_gruode.objectives.sac import masked_mean

__all__ = ["ACTOR_Q", "RecurrentTD3Loss"]

#: What the TD3 actor maximises: Q1 (Fujimoto et al., TorchRL) or min(Q1, Q2) (pomdp-baselines).
ACTOR_Q = ("first", "min")


class RecurrentTD3Loss(RecurrentLossMixin, TD3Loss):
    """TD3 on ``[slices, time]`` batches with separate (or shared) context encoders.

    As :class:`~torchrl_gruode.objectives.RecurrentSACLoss`, on TorchRL's
    ``TD3Loss``: target policy noise 0.2 clipped at 0.5, a target actor (and a
    target actor encoder when ``target_encoders``), the actor loss on Q1
    (``actor_q="first"``, Fujimoto et al.'s and TorchRL's) or on ``min(Q1, Q2)``
    (``actor_q="min"``, pomdp-baselines' recurrent TD3). Call
    :meth:`losses` with ``actor=False`` on the steps between delayed actor
    updates: the actor encoder then runs without gradients (only the target's
    next actions need it) and ``loss_actor`` / ``loss_kl_actor`` are absent. The
    target is TorchRL's one-step TD (``ValueEstimators.TD0``); keys as in
    :class:`~torchrl_gruode.objectives.RecurrentSACLoss` (``set_keys``, ``in_keys``).

    Args:
        actor_network: the deterministic actor head (reads observation and
            ``"actor_context"``, writes ``"action"``).
        qvalue_network: the Q head.
        actor_encoder, critic_encoder: the context encoders (``critic_encoder=None``
            shares the actor's).

    Keyword Args:
        action_spec: the env's (bounded) action spec.
        gamma, policy_noise, noise_clip, num_qvalue_nets, loss_function: TD3's.
        actor_q: ``"first"`` (the actor maximises Q1) or ``"min"`` (the smaller of the
            twin Qs, as pomdp-baselines' TD3).
        kl_weight, kl_prior, kl_reduction, target_encoders, burn_in, observation_key:
            as in :class:`~torchrl_gruode.objectives.RecurrentSACLoss`.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> agent = make_agent(3, 1, algo="td3", encoder="gru", hidden_size=16)
        >>> sorted(n for n, _ in agent.loss.named_children() if n.startswith("target_"))
        ['target_actor_encoder_params', 'target_actor_network_params', 'target_critic_encoder_params', 'target_qvalue_network_params']
        >>> agent.loss.out_keys
        ['loss_qvalue', 'q_value', 'loss_actor', 'loss_kl_critic', 'kl_critic', 'loss_kl_actor', 'kl_actor']
    """

    @dataclass
    class _AcceptedKeys(TD3Loss._AcceptedKeys, RecurrentKeys):
        """TorchRL's TD3 keys and the recurrent plumbing's (``observation``, ``is_init``, ``mask``)."""

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    _terms = ["loss_qvalue", "q_value", "loss_actor"]

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: TensorDictModule,
        actor_encoder: ContextEncoder,
        critic_encoder: ContextEncoder | None = None,
        *,
        action_spec: TensorSpec,
        gamma: float = 0.99,
        policy_noise: float = 0.2,
        noise_clip: float = 0.5,
        num_qvalue_nets: int = 2,
        loss_function: str = "l2",
        actor_q: str = "first",
        kl_weight: float = 0.5,
        kl_prior: str = "previous",
        kl_reduction: str = "sum",
        target_encoders: bool = True,
        burn_in: int = 0,
        observation_key: NestedKey = keys.OBSERVATION,
    ):
        if actor_q not in ACTOR_Q:
            raise ValueError(f"actor_q must be one of {ACTOR_Q}, got actor_q={actor_q!r}")
        # TD3Loss.value_loss feeds the target Q with what it selected for the
        # target actor (its in_keys only): the critic context must ride along.
        passthrough = TensorDictModule(
            nn.Identity(), in_keys=[self.critic_context_key], out_keys=[self.critic_context_key]
        )
        super().__init__(
            TensorDictSequential(actor_network, passthrough),
            qvalue_network,
            action_spec=action_spec,
            num_qvalue_nets=num_qvalue_nets,
            policy_noise=policy_noise,
            noise_clip=noise_clip,
            loss_function=loss_function,
            deactivate_vmap=True,  # a loop over the critics, faster than vmap (see RecurrentSACLoss)
        )
        self._register_encoders(
            actor_encoder,
            critic_encoder,
            target_actor_encoder=True,
            target_encoders=target_encoders,
            kl_weight=kl_weight,
            kl_prior=kl_prior,
            kl_reduction=kl_reduction,
            burn_in=burn_in,
            observation_key=observation_key,
        )
        self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)  # one-step TD targets
        self.actor_q = actor_q

    def losses(self, batch: TensorDictBase, *, actor: bool = True, critic: bool = True) -> TensorDict:
        """The value loss (and, when ``actor``, the actor loss) for a ``[slices, time]`` batch;
        ``critic=False``: the actor-side terms only (actor loss, actor KL: the actor pass of
        ``Updater(sequential=True)``, with no value loss and no target passes)."""
        td_value, td_actor, outputs = self._passes(batch, actor=actor, critic=critic)
        out = {}
        if critic:
            loss_qvalue, meta = self.value_loss(td_value)
            out["loss_qvalue"] = loss_qvalue
            out["q_value"] = masked_mean(meta["pred_value"], td_value.get(keys.MASK))
        if actor and self.actor_q == "first":
            out["loss_actor"], _ = self.actor_loss(td_actor)  # TorchRL's: -Q1
        elif actor:
            out["loss_actor"] = self.twin_actor_loss(td_actor, reduce="min")
        out.update(self._context_kl(outputs, actor=actor, critic=critic))
        return TensorDict(out, batch_size=[])

    def twin_actor_loss(self, td_actor: TensorDictBase, *, reduce: str = "min") -> torch.Tensor:
        """``-Q(o, pi(o, c), c)`` masked-averaged, Q the ``min`` (or ``first``) of the twin heads.

        The actor's action carries the gradient; the Q heads' parameters are detached
        (the critic learns from the value loss only), as in TorchRL's ``actor_loss``,
        which this equals with ``reduce="first"``.

        Examples:
            >>> import torch
            >>> from torchrl_gruode.agents import make_agent
            >>> loss = make_agent(3, 1, algo="td3", encoder="mlp", hidden_size=8, context_size=2).loss
            >>> td = TensorDict({"observation": torch.randn(4, 5, 3),
            ...     "actor_context": torch.randn(4, 5, 4), "critic_context": torch.randn(4, 5, 4),
            ...     ("collector", "mask"): torch.ones(4, 5, dtype=torch.bool)}, [4, 5])
            >>> mine, theirs = loss.twin_actor_loss(td, reduce="first"), loss.actor_loss(td)[0]
            >>> torch.allclose(mine, theirs)
            True
            >>> bool(loss.twin_actor_loss(td, reduce="min") >= theirs)
            True
        """
        if reduce not in ACTOR_Q:
            raise ValueError(f"reduce must be one of {ACTOR_Q}, got reduce={reduce!r}")
        td = td_actor.select(*self.actor_network.in_keys, strict=False)
        with self.actor_network_params.to_module(self.actor_network):
            td = self.actor_network(td)
        q_in = td.select(*self.qvalue_network.in_keys, strict=False)
        values = []
        for params in self.qvalue_network_params.detach().unbind(0):
            with params.to_module(self.qvalue_network):
                out = self.qvalue_network(q_in.copy())
            values.append(out.get(self.tensor_keys.state_action_value).squeeze(-1))
        q = values[0] if reduce == "first" else torch.stack(values).amin(0)
        return masked_mean(-q, td_actor.get(keys.MASK))
