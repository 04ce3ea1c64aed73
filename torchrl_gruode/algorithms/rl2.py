"""RL2 (Duan et al. 2016): on-policy PPO whose recurrent core keeps its state across a trial.

A *trial* is ``episodes_per_trial`` episodes of one task. The recurrent state of the
actor (and critic) encoder is carried from step to step across the episodes of a
trial and reset only where a trial starts (``is_init``), so the policy can adapt to
the task it is in: that is the RL2 meta-learner. On the meta tasks
(``SemiCircle``, ``Wind``, ``HalfCheetahDir``) one env episode already is the task's
rollouts (e.g. 2 rollouts of 60 steps of one goal), so ``episodes_per_trial=1``
gives the paper's trial; ``episodes_per_trial=k`` chains ``k`` such episodes on one
task (:class:`~torchrl_gruode.training.on_policy.TrialEnv`). The on-policy loop
that collects and updates is :mod:`torchrl_gruode.training.on_policy`.

Pieces, all TorchRL's where TorchRL has them:

* the actor: encoder -> MLP -> ``(loc, scale)`` -> ``TanhNormal`` over the action box,
  a ``ProbabilisticActor`` that writes ``log pi(a | history)`` at :attr:`RL2.log_prob_key`
  when collecting. TanhNormal rather than a clipped Normal: the sampled action is
  the action the env executes (every task's box is ``[-1, 1]``), so the stored
  log-probability is that of the executed action, and it matches the heads of
  SAC in this library; its entropy has no closed form, so ``ClipPPOLoss`` estimates
  it by one reparameterised sample per step.
* the critic: encoder -> MLP -> ``state_value`` (a ``ValueOperator``).
* the loss: TorchRL's ``ClipPPOLoss`` on the heads (:class:`RL2Loss` runs the
  encoders over whole trials first and feeds it the contexts), advantages by
  TorchRL's ``GAE`` (``value_network=None``: the values come from one encoder pass
  over the collected rows).
* a trial's end is terminal for the advantage (RL2's objective is the return of the
  trial, a finite horizon); a trial cut by the end of a collected batch bootstraps
  from the value of its next step, whose state continues the trial. With
  ``advantage_cut="rollout"`` the advantages stop at each rollout's end instead, as
  VariBAD's code (its ``use_proper_time_limits`` with a time limit per rollout; see
  :class:`RL2Loss`).

The context KL term of the library (``loss.kl_weight``) is added for the actor and
critic encoders when its weight is > 0; its default here is 0 (:attr:`RL2.default_kl_weight`,
what ``loss.kl_weight`` defaults to with ``algo=rl2``), as Duan et al.'s RL2 has none.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Optional  # noqa: UP035 (OmegaConf reads it at runtime)

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss, LossModule
from torchrl.objectives.value import GAE

from torchrl_gruode import keys
from torchrl_gruode.algorithms.base import Algorithm, register_algorithm
from torchrl_gruode.algorithms.heads import MLPHead, fp32_output
from torchrl_gruode.argcheck import check, one_of, positive_int, positive_int_or_none
from torchrl_gruode.modules.acting import ActingPolicy
from torchrl_gruode.modules.diag_gaussian import DiagGaussianParams
from torchrl_gruode.modules.encoders import ContextEncoder, EncoderOutput
from torchrl_gruode.modules.head_inputs import head_inputs
from torchrl_gruode.modules.running_norm import NormalizedInputs, RunningNorm, find_input_norm
from torchrl_gruode.objectives.context_kl import ContextKLLoss
from torchrl_gruode.objectives.recurrent import ACTOR_CONTEXT, CRITIC_CONTEXT, slice_mask

__all__ = ["ACTION_DISTRIBUTIONS", "ADVANTAGE_CUTS", "ADVANTAGE_SCOPES", "MINIBATCHES_OF", "CRITIC_LOSSES", "HEAD_ACTIVATIONS", "LOG_PROB_KEY", "RL2", "RL2ActingPolicy", "RL2Config", "RL2Loss"]

#: Where the collection policy writes ``log pi(a | history)`` (TorchRL's default name).
LOG_PROB_KEY = "action_log_prob"
STATE_VALUE = "state_value"
ADVANTAGE = "advantage"
VALUE_TARGET = "value_target"
#: The value errors of PPO's critic (``ClipPPOLoss``'s ``loss_critic_type``): squared, or Huber.
CRITIC_LOSSES = ("l2", "smooth_l1")
#: The policy's action distributions: ``"tanh_normal"`` (TorchRL's ``TanhNormal`` over the
#: box, state-dependent scale), ``"normal"`` (a Normal with a learned state-independent std,
#: the action unbounded, clamped by the env or MuJoCo: VariBAD's ``DiagGaussian``, its RL2 config)
#: and ``"tanh_mean_normal"`` (that Normal around ``tanh`` of the mean: VariBAD's
#: ``norm_actions_pre_sampling``, its HalfCheetahDir config); see :class:`DiagGaussianParams`.
ACTION_DISTRIBUTIONS = ("tanh_normal", "normal", "tanh_mean_normal")
#: Over what PPO's advantages are standardised (``advantage_scope``): each minibatch
#: (TorchRL's ``ClipPPOLoss``) or the whole collected batch (VariBAD's ``PPO.update``).
ADVANTAGE_SCOPES = ("minibatch", "batch")
#: Where the advantages' recursion stops inside a trial (``advantage_cut``): only at the trial's
#: end, which is terminal (Duan et al.'s RL2: the trial's return), or at every rollout's end
#: (VariBAD's code: a time limit per rollout, the trial's end included, none terminal).
ADVANTAGE_CUTS = ("trial", "rollout")
#: What PPO's minibatches are random groups of (``minibatches_of``): whole trials or single steps.
MINIBATCHES_OF = ("trials", "steps")
#: The heads' hidden activations (``head_activation``): ReLU, or VariBAD's tanh.
HEAD_ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh}


class RL2Loss(LossModule):
    """PPO on recurrent encoders: TorchRL's ``ClipPPOLoss`` and ``GAE`` fed by encoder passes.

    Two calls per collected batch: :meth:`advantages` (no gradient) writes the values,
    ``advantage`` and ``value_target`` of every step of the ``[rows, time]`` batch the
    collector returned; :meth:`losses` (with gradients) runs the encoders over a
    minibatch of whole trials ``[trials, time]`` (padded, ``("collector", "mask")``),
    then ``ClipPPOLoss`` on the real steps, plus the context KL terms.

    Args:
        actor_head: a ``ProbabilisticActor`` on ``(observation, actor context)``.
        value_head: a ``ValueOperator`` on ``(observation, critic context)`` writing ``state_value``.
        actor_encoder, critic_encoder: the encoders (``critic_encoder=None``: one shared encoder).

    Keyword Args:
        clip_epsilon, entropy_coef, critic_coef, normalize_advantage: ``ClipPPOLoss``'s
            (with ``critic_loss="l2"``: ``critic_coef * (V - target)^2``).
        advantage_scope: with ``normalize_advantage``, over what the advantages are
            standardised: ``"minibatch"`` (``ClipPPOLoss``'s, each minibatch of trials) or
            ``"batch"`` (once over every step of the collected batch, in :meth:`advantages`,
            with VariBAD's ``1e-5`` added to the std: its ``PPO.update``).
        critic_loss: ``ClipPPOLoss``'s ``loss_critic_type``: ``"l2"`` or ``"smooth_l1"`` (Huber,
            VariBAD's ``ppo_use_huberloss``).
        clip_value: None, or keep ``V`` within ``clip_value`` of the collected value
            (``ClipPPOLoss``'s ``clip_value``: the larger of the clipped and unclipped errors,
            VariBAD's ``ppo_use_clipped_value_loss`` with its ``ppo_clip_param``).
        normalize_reward: GAE (and so the value targets) reads each reward divided by the
            running standard deviation of the discounted return (all steps of every
            collected batch so far; the return restarts at each trial start) and clipped to
            ``[-10, 10]``: VariBAD's ``norm_rew_for_policy`` (OpenAI baselines'
            ``VecNormalize``). The encoders still read the raw rewards, as VariBAD's. The
            running moments are buffers of the loss: checkpoints keep them.
        gamma, gae_lambda: ``GAE``'s.
        kl_weight, kl_prior, kl_reduction: the context KL terms
            (:class:`~torchrl_gruode.objectives.ContextKLLoss`).

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> loss = make_agent(3, 1, algo="rl2", encoder="gru", hidden_size=8).loss
        >>> type(loss.ppo).__name__, type(loss.gae).__name__, loss.shared_encoder
        ('ClipPPOLoss', 'GAE', False)
    """

    #: Keys of each step that :meth:`losses` reads besides the encoders' inputs and PPO's
    #: (the on-policy loop keeps them when it cuts a batch into trials).
    trial_keys: tuple[NestedKey, ...] = ()

    @property
    def model_keys(self) -> list[NestedKey]:
        """What :meth:`model_losses` reads of each step (what a trial buffer stores): none for RL2."""
        return []

    def model_losses(self, batch: TensorDictBase, **_) -> dict[str, Tensor]:
        """The terms of a model's own update on trials from its buffer (see
        :meth:`RL2.model_batches`); RL2 has no model."""
        raise NotImplementedError(f"{type(self).__name__} has no model trained apart from PPO")

    def __init__(
        self,
        actor_head: ProbabilisticActor,
        value_head: TensorDictModuleBase,
        actor_encoder: ContextEncoder,
        critic_encoder: ContextEncoder | None = None,
        *,
        clip_epsilon: float = 0.2,
        entropy_coef: float = 0.01,
        critic_coef: float = 0.5,
        normalize_advantage: bool = True,
        critic_loss: str = "l2",
        clip_value: float | None = None,
        normalize_reward: bool = False,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        kl_weight: float = 0.0,
        kl_prior: str = "previous",
        kl_reduction: str = "sum",
        advantage_scope: str = "minibatch",
        advantage_cut: str = "trial",
        rollout_len: int | None = None,
    ):
        super().__init__()
        self.advantage_cut = one_of(advantage_cut, "advantage_cut", ADVANTAGE_CUTS)
        if advantage_cut == "rollout":
            rollout_len = positive_int(rollout_len, "rollout_len (the steps of a rollout, for advantage_cut='rollout')")
        #: with ``advantage_cut="rollout"``: every ``rollout_len``-th step of a trial ends a rollout
        self.rollout_len = rollout_len
        one_of(advantage_scope, "advantage_scope", ADVANTAGE_SCOPES)
        #: True: :meth:`advantages` standardises the batch's advantages (``ClipPPOLoss`` does not)
        self.batch_advantage_norm = bool(normalize_advantage) and advantage_scope == "batch"
        self.normalize_reward = bool(normalize_reward)
        if self.normalize_reward:  # baselines' RunningMeanStd of the discounted return
            self.return_moments = RunningNorm((), unbiased=False, dtype=torch.float64)
        self.shared_encoder = critic_encoder is None or critic_encoder is actor_encoder
        self.actor_encoder = actor_encoder
        self.critic_encoder = actor_encoder if self.shared_encoder else critic_encoder
        self.ppo = ClipPPOLoss(
            actor_head, value_head, clip_epsilon=clip_epsilon, entropy_coeff=entropy_coef,
            critic_coeff=critic_coef, loss_critic_type=critic_loss,
            normalize_advantage=normalize_advantage and not self.batch_advantage_norm, clip_value=clip_value,
        )  # fmt: skip
        self.ppo.set_keys(sample_log_prob=LOG_PROB_KEY, value=STATE_VALUE)
        # the heads' running moments of their inputs (RL2(normalize_inputs=True); None: raw inputs)
        self.__dict__["actor_norm"] = find_input_norm(actor_head)
        self.__dict__["critic_norm"] = find_input_norm(value_head)
        self.gae = GAE(gamma=gamma, lmbda=gae_lambda, value_network=None)
        self.kl_weight = float(kl_weight)
        self.kl = ContextKLLoss(weight=kl_weight, prior=kl_prior, reduction=kl_reduction)

    @property
    def encoders(self) -> list[ContextEncoder]:
        """The distinct encoders (one when shared)."""
        return [self.actor_encoder] if self.shared_encoder else [self.actor_encoder, self.critic_encoder]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The loss terms of a minibatch of trials (see :meth:`losses`)."""
        return self.losses(tensordict)

    # ------------------------------------------------------------- values
    def _value(self, td: TensorDictBase, features: Tensor) -> Tensor:
        head_in = TensorDict(
            {keys.OBSERVATION: td.get(keys.OBSERVATION), CRITIC_CONTEXT: features}, batch_size=td.shape
        )
        return self.ppo.critic_network(head_in).get(STATE_VALUE)

    @torch.no_grad()
    def advantages(self, data: TensorDictBase) -> TensorDictBase:
        """Write ``state_value``, ``("next", "state_value")``, ``advantage``, ``value_target``.

        ``data`` is what the collector returned, ``[rows, time]`` (or ``[time]``), each
        row consecutive steps of one env that start at a trial start. The critic
        encoder runs once over each row plus the row's last next step (so a trial the
        batch cuts bootstraps from a state that continues it); the end of a trial is
        terminal. Returns ``data`` (2-D).
        """
        rows = data if data.ndim == 2 else data.unsqueeze(0)
        enc = self.critic_encoder
        inputs = [k for k in enc.in_keys if k not in enc.state_keys and k != keys.IS_INIT]
        seq = rows.select(*inputs, keys.IS_INIT)
        last = rows.get("next")[:, -1:].select(*inputs)
        last.set(keys.IS_INIT, torch.zeros(*last.shape, 1, dtype=torch.bool, device=last.device))
        seq = torch.cat([seq, last], 1)
        features = enc.encode(seq).features
        # the values as collected, before the batch moves the heads' input moments (VariBAD's
        # value_preds come from collection; its update_rms runs in PPO.update, after them)
        values = self._value(seq, features)
        if self.actor_norm is not None or self.critic_norm is not None:
            self.update_input_norms(rows, features[:, :-1])
        self.keep_collected_features(rows, features[:, :-1])
        rows.set(STATE_VALUE, values[:, :-1])
        rows.set(("next", STATE_VALUE), values[:, 1:])
        done = rows.get(("next", keys.DONE))
        reward = rows.get(("next", keys.REWARD))
        if self.normalize_reward:
            reward = self.normalized_reward(reward, rows.get(keys.IS_INIT))
        terminated = done  # the trial's end is its horizon
        if self.advantage_cut == "rollout":
            ends = self.rollout_ends(rows.get(keys.IS_INIT))
            # the step before a rollout's end bootstraps from that end's value and no step's
            # recursion crosses an end (VariBAD's bad_masks); the ends' own terms are overwritten
            # below, so a trial's end stays terminal only where it ends no rollout
            done = done | torch.cat([ends[:, 1:], torch.zeros_like(ends[:, :1])], 1) | ends
        est = TensorDict(
            {
                STATE_VALUE: values[:, :-1],
                "next": {
                    STATE_VALUE: values[:, 1:], keys.REWARD: reward,
                    keys.DONE: done, keys.TERMINATED: terminated,
                },
            },
            batch_size=rows.shape,
        )  # fmt: skip
        est = self.gae(est, time_dim=1)
        advantage = est.get(ADVANTAGE)
        if self.advantage_cut == "rollout":  # a rollout's last step: no advantage, its value as target
            advantage = torch.where(ends, 0.0, advantage)
            est.set(VALUE_TARGET, torch.where(ends, values[:, :-1], est.get(VALUE_TARGET)))
        if self.batch_advantage_norm:  # every collected step is real (whole rows of the collector)
            advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-5)
        rows.set(ADVANTAGE, advantage)
        rows.set(VALUE_TARGET, est.get(VALUE_TARGET))
        return rows

    def rollout_ends(self, is_init: Tensor) -> Tensor:
        """Which steps of ``[rows, time]`` rows end a rollout: every :attr:`rollout_len`-th step
        from each trial's start (``is_init``; a row starts a trial), the trial's last included.

        Examples:
            >>> from torchrl_gruode.agents import make_agent
            >>> agent = make_agent(2, 2, algo="rl2", encoder="gru", hidden_size=4, advantage_cut="rollout", rollout_len=2)
            >>> is_init = torch.tensor([[True, False, False, False, True, False]]).unsqueeze(-1)
            >>> agent.loss.rollout_ends(is_init).squeeze(-1).tolist()
            [[False, True, False, True, False, True]]
        """
        start = is_init.bool().squeeze(-1)
        steps = torch.arange(start.shape[1], device=start.device).expand_as(start)
        last_start = torch.where(start, steps, torch.zeros_like(steps)).cummax(1).values
        return ((steps - last_start + 1) % self.rollout_len == 0).unsqueeze(-1)

    @torch.no_grad()
    def update_input_norms(self, rows: TensorDictBase, critic_features: Tensor) -> None:
        """Merge the collected batch's head inputs ``(observation, context)`` into the heads'
        running moments (VariBAD's ``update_rms``, before the PPO epochs), then score the
        collected actions again under the policy with the new moments, so PPO's ratio starts
        at 1 (VariBAD's ``before_update``). ``critic_features``: the critic encoder's over ``rows``."""
        obs = rows.get(keys.OBSERVATION)
        if self.critic_norm is not None:
            self.critic_norm.update(torch.cat([obs, critic_features], -1))
        if self.actor_norm is None:
            return
        if self.shared_encoder:
            actor_features = critic_features
        else:
            enc = self.actor_encoder
            actor_features = enc.encode(rows.select(*[k for k in enc.in_keys if k not in enc.state_keys])).features
        self.actor_norm.update(torch.cat([obs, actor_features], -1))
        td = TensorDict({keys.OBSERVATION: obs, ACTOR_CONTEXT: actor_features}, batch_size=rows.shape)
        rows.set(LOG_PROB_KEY, self.ppo.actor_network.get_dist(td).log_prob(rows.get(keys.ACTION)))

    @torch.no_grad()
    def normalized_reward(self, reward: Tensor, is_init: Tensor) -> Tensor:
        """``reward`` (``[rows, time, 1]``) over the running std of the discounted return, clipped.

        The return ``R_t = gamma * R_{t-1} + r_t`` restarts at each trial start
        (``is_init``); the running moments take every ``R_t`` of the batch (Chan et al.'s
        parallel update, as baselines' ``RunningMeanStd.update``), then each reward is divided by
        ``sqrt(var + 1e-8)`` and clipped to ``[-10, 10]``. Baselines updates the moments
        step by step before scaling each step's reward; here the batch's update comes
        first, then the whole batch is scaled.
        """
        gamma = float(self.gae.gamma)  # the discount of the advantages
        returns = torch.empty_like(reward, dtype=torch.float64)
        running = torch.zeros_like(reward[:, 0], dtype=torch.float64)
        start = is_init.reshape(reward.shape).bool()
        for t in range(reward.shape[1]):
            running = torch.where(start[:, t], 0.0, running) * gamma + reward[:, t].double()
            returns[:, t] = running
        self.return_moments.update(returns)
        return (reward * self.return_moments.scale().to(reward.dtype)).clamp(-10.0, 10.0)

    def keep_collected_features(self, rows: TensorDictBase, features: Tensor) -> None:
        """A hook of :meth:`advantages`: ``features`` are the critic encoder's over ``rows``
        as collected (before the batch's updates); a subclass may keep them. RL2 does not."""

    # --------------------------------------------------------------- loss
    def losses(self, batch: TensorDictBase, *, actor: bool = True) -> TensorDictBase:
        """``loss_objective``, ``loss_critic``, ``loss_entropy`` (and ``loss_kl_*``) of trials.

        ``batch`` is ``[trials, time]``, each row one trial from its start (padded where
        ``("collector", "mask")`` is False), with the collected ``action`` and its
        ``action_log_prob`` and the ``advantage``/``value_target`` of :meth:`advantages`.
        ``actor`` is accepted for :class:`~torchrl_gruode.training.Updater` (PPO
        always updates the actor).
        """
        mask = slice_mask(batch)
        actor_out = self.actor_encoder.encode(batch, valid=mask)
        critic_out = actor_out if self.shared_encoder else self.critic_encoder.encode(batch, valid=mask)
        return TensorDict(self.trial_terms(batch, mask, actor_out, critic_out), batch_size=[])

    def trial_terms(
        self, batch: TensorDictBase, mask: Tensor, actor_out: EncoderOutput, critic_out: EncoderOutput
    ) -> dict[str, Tensor]:
        """The terms of :meth:`losses` from the encoder passes over ``batch`` (``features`` feed the
        heads, ``loc``/``scale`` the KL terms), as a dict: :meth:`ppo_terms` and, with
        ``kl_weight > 0``, :meth:`kl_terms`."""
        terms = self.ppo_terms(batch, mask, actor_out.features, critic_out.features)
        if self.kl_weight > 0:
            named = {"critic": critic_out} if self.shared_encoder else {"actor": actor_out, "critic": critic_out}
            terms.update(self.kl_terms(batch, mask, named))
        return terms

    def ppo_terms(
        self, batch: TensorDictBase, mask: Tensor, actor_features: Tensor, critic_features: Tensor
    ) -> dict[str, Tensor]:
        """``ClipPPOLoss``'s terms (and its logged entropy, clip fraction, approximate KL) on the
        real steps of ``batch``, the heads reading ``(observation, features)``."""
        td = TensorDict(
            {
                keys.OBSERVATION: batch.get(keys.OBSERVATION),
                ACTOR_CONTEXT: actor_features,
                CRITIC_CONTEXT: critic_features,
                keys.ACTION: batch.get(keys.ACTION),
                LOG_PROB_KEY: batch.get(LOG_PROB_KEY),
                ADVANTAGE: batch.get(ADVANTAGE),
                VALUE_TARGET: batch.get(VALUE_TARGET),
                STATE_VALUE: batch.get(STATE_VALUE),
            },
            batch_size=batch.shape,
        )[mask]
        out = self.ppo(td)
        terms = {k: out.get(k) for k in ("loss_objective", "loss_critic", "loss_entropy") if k in out.keys()}
        for k in ("entropy", "clip_fraction", "kl_approx"):
            if k in out.keys():
                terms[k] = out.get(k).detach()
        return terms

    def kl_terms(self, batch: TensorDictBase, mask: Tensor, outputs: dict[str, EncoderOutput]) -> dict[str, Tensor]:
        """``loss_kl_<name>`` and ``kl_<name>`` of each named encoder pass: the KL of each context
        to the previous one (:class:`~torchrl_gruode.objectives.ContextKLLoss`, ``kl_weight``)."""
        terms = {}
        for name, enc_out in outputs.items():
            kl_td = TensorDict(
                {self.kl.tensor_keys.loc: enc_out.loc, self.kl.tensor_keys.scale: enc_out.scale,
                 self.kl.tensor_keys.is_init: batch.get(keys.IS_INIT), self.kl.tensor_keys.mask: mask},
                batch_size=batch.shape,
            )  # fmt: skip
            kl = self.kl(kl_td)
            terms[f"loss_kl_{name}"] = kl["loss_kl_context"]
            terms[f"kl_{name}"] = kl["kl_context"]
        return terms


class RL2ActingPolicy(ActingPolicy):
    """The batch-1 collection path of :class:`~torchrl_gruode.modules.acting.ActingPolicy`, sampling
    TorchRL's ``TanhNormal`` and writing its ``log_prob`` of the action at :data:`LOG_PROB_KEY`.

    The encoder step and the head run on the acting policy's cached weights; the
    distribution is the one the loss rebuilds from the same ``(loc, scale)`` (TorchRL's
    ``TanhNormal`` over the action box; on the ``[-1, 1]`` box of every task its safe-tanh
    sample and its ``log_prob`` of that action are written out, since building it costs
    more than the step), so the stored log-probability is the one PPO's ratio starts from. Measured (GRU-ODE 128, MLP [128, 128], one thread, a shared machine):
    615 us a step against 1201 us for the full TensorDict policy and 499 us for SAC's fast path.

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from torchrl_gruode.agents import make_agent
        >>> from torchrl_gruode.training import make_task_env
        >>> agent = make_agent(2, 2, algo="rl2", encoder="gru", hidden_size=8)
        >>> env = make_task_env("Wind", seed=0, agent=agent)
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     td = agent.exploration_policy(env.reset())
        >>> td["action"].shape, td["action_log_prob"].shape
        (torch.Size([2]), torch.Size([]))
    """

    def __init__(self, encoders, net, full_policy, *, low: Tensor, high: Tensor, distribution: str = "tanh_normal"):
        super().__init__(encoders, net, full_policy, kind="tanh_normal")
        self.low, self.high = low, high
        self.tanh_normal = distribution == "tanh_normal"  # else the Normal of DiagGaussianParams
        self.unit_box = bool((low == -1).all() and (high == 1).all())
        self.out_keys = [*self.out_keys, LOG_PROB_KEY]

    def _act(self, xp, tensordict, obs, batch, n, mode):
        features = None
        for step in self._steps:
            feats, states = step(xp, tensordict, n)
            for key, value in zip(step.enc.state_keys, states):
                tensordict.set(("next", key), value)
            if features is None:
                features = feats
        loc, scale = self._head(xp, xp.array(obs.reshape(n, -1)), features)
        loc, scale = xp.tensor(loc), xp.tensor(scale)
        if not self.tanh_normal:  # IndependentNormal's sample (its stream) and log_prob, written out
            eps = torch.randn(loc.shape, dtype=loc.dtype) if mode is ExplorationType.RANDOM else 0.0
            action = loc + eps * scale
            log_prob = (-((action - loc) / scale).pow(2) / 2 - scale.log() - math.log(math.sqrt(2 * math.pi))).sum(-1)
        elif self.unit_box:  # TanhNormal's sample and log_prob, written out (its set-up costs more)
            pre = loc + torch.randn(loc.shape, dtype=loc.dtype) * scale if mode is ExplorationType.RANDOM else loc
            lim = 1.0 - torch.finfo(loc.dtype).resolution  # TorchRL's safe tanh and atanh
            action = pre.tanh().clamp(-lim, lim)
            x = action.atanh()  # the pre-image TanhNormal.log_prob reconstructs from the action
            normal = -((x - loc) / scale).pow(2) / 2 - scale.log() - math.log(math.sqrt(2 * math.pi))
            log_prob = (normal - 2 * (math.log(2.0) - x - nn.functional.softplus(-2 * x))).sum(-1)
        else:
            dist = TanhNormal(loc, scale, low=self.low, high=self.high)
            action = dist.rsample() if mode is ExplorationType.RANDOM else dist.deterministic_sample
            log_prob = dist.log_prob(action)
        tensordict.set(keys.ACTION, action.reshape(*batch, -1))
        tensordict.set(LOG_PROB_KEY, log_prob.reshape(batch))
        return tensordict


@register_algorithm("rl2")
class RL2(Algorithm):
    """RL2: PPO with a trial-level recurrent state (Duan et al. 2016), trained on fresh rollouts.

    The loss is :class:`RL2Loss` (TorchRL's ``ClipPPOLoss`` and ``GAE``); the loop is
    :func:`torchrl_gruode.training.on_policy.train` (``recipes/train.py algo=rl2``).
    Collection samples the tanh-Gaussian and writes its log-probability at
    :attr:`log_prob_key`; evaluation takes its deterministic action. Parameter groups:
    ``actor`` (the policy head), ``critic`` (the value head), ``encoders``.

    Keyword Args:
        clip_epsilon: PPO's clipping range (> 0).
        entropy_coef: weight of the entropy bonus (>= 0).
        critic_coef: weight of the value error (>= 0).
        critic_loss: the value error, one of :data:`CRITIC_LOSSES`: ``"l2"`` (squared) or
            ``"smooth_l1"`` (Huber, as VariBAD's PPO).
        clip_value: None (default), or a number > 0: the value error is the larger of the
            unclipped one and that of ``V`` kept within ``clip_value`` of its value at
            collection (VariBAD's clipped value loss, with ``clip_epsilon``'s value there).
        normalize_reward: scale the rewards GAE reads by the running std of the discounted
            return, clipped to ``[-10, 10]`` (VariBAD's ``norm_rew_for_policy``; see
            :class:`RL2Loss`).
        gae_lambda: GAE's lambda, in [0, 1].
        normalize_advantage: standardise the advantages of each minibatch.
        ppo_epochs: passes over each collected batch (>= 1).
        num_minibatches: minibatches of whole trials per pass (>= 1).
        episodes_per_trial: episodes of one task the recurrent state is carried across
            (>= 1; on the meta tasks one episode already holds the task's rollouts).
        num_envs: envs collecting side by side (>= 1; > 1: a TorchRL batched env).
        parallel_envs: with ``num_envs > 1``, TorchRL's ``ParallelEnv`` (one process
            per env) instead of ``SerialEnv`` (all in this process).
        normalize_inputs: the heads read their inputs over running means and variances
            (:class:`~torchrl_gruode.modules.running_norm.NormalizedInputs`), moved once per
            collected batch (VariBAD's ``norm_*_for_policy``).
        action_distribution: one of :data:`ACTION_DISTRIBUTIONS` (default ``"tanh_normal"``).
        init_std: the initial std of the ``"normal"`` and ``"tanh_mean_normal"``
            distributions (> 0; VariBAD's ``policy_init_std``, 1.0).
        skip_first_update: the run's first collected batch only fills the trial buffer
            (no advantages, input-normaliser, PPO or model step), as VariBAD's code, which
            updates from its second iteration on.
        head_activation: the actor's and the critic's hidden activation, a key of
            :data:`HEAD_ACTIVATIONS` (``"relu"``, default; ``"tanh"``: VariBAD's PPO
            policies, ``policy_activation_function``).
        advantage_scope: with ``normalize_advantage``, standardise the advantages per
            minibatch (``"minibatch"``, default: ``ClipPPOLoss``'s) or once over the
            collected batch (``"batch"``: VariBAD's); see :class:`RL2Loss`.
        advantage_cut: one of :data:`ADVANTAGE_CUTS`: ``"trial"`` (default: the advantages
            run through a trial's rollouts to its end, which is terminal) or ``"rollout"``
            (VariBAD's code, whose PPO stops them at a time limit per rollout,
            ``use_proper_time_limits``: a rollout's last step, the trial's included, gets
            advantage 0 and its own value as target, the step before bootstraps from that
            value, and no end is terminal).
        rollout_len: the steps of a rollout for ``advantage_cut="rollout"``; None: the
            task's (:meth:`task_defaults`: a meta task's rollout length; the cut is refused
            on other tasks, whose episodes may end early).
        heads_read_observation: the actor and the critic read the observation beside the
            context (default); False: the context alone (VariBAD's RL2 policy,
            ``pass_state_to_policy=False``).
        context_relu: the heads read ``relu`` of the context (VariBAD's
            ``add_nonlinearity_to_latent``, its RL2 setting); not with ``normalize_inputs``
            (VariBAD takes the ReLU before its normaliser, the library's heads after).
        head_observation_embedding, head_context_embedding: None (default: the input as it is) or the
            width of a ``Linear`` + ``head_activation`` embedding of it in each head (VariBAD's
            ``policy_state_embedding_dim`` and ``policy_latent_embedding_dim``, 64 and 64 in its
            HalfCheetahDir config; its actor and critic share theirs, here each head has its
            own). See :class:`~torchrl_gruode.modules.head_inputs.HeadInputs`.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> agent = make_agent(2, 2, algo="rl2", encoder="gruode", hidden_size=8, ppo_epochs=4)
        >>> agent.training, agent.algorithm.ppo_epochs, sorted(agent.parameter_groups())
        ('on_policy_rollouts', 4, ['actor', 'critic', 'encoders'])
        >>> RL2(gae_lambda=1.5)
        Traceback (most recent call last):
        ...
        ValueError: gae_lambda must be in [0, 1], got gae_lambda=1.5
        >>> RL2(episodes_per_trial=0)
        Traceback (most recent call last):
        ...
        ValueError: episodes_per_trial must be an int >= 1, got episodes_per_trial=0
        >>> RL2(critic_loss="l1")
        Traceback (most recent call last):
        ...
        ValueError: critic_loss='l1' is not supported; expected one of ('l2', 'smooth_l1')
    """

    training = "on_policy_rollouts"
    has_targets = False
    #: PPO's minibatches are of whole trials (RL2's encoders run over them; on-policy VariBAD
    #: may take single steps: its ``minibatches_of``)
    minibatches_of = "trials"
    log_prob_key = LOG_PROB_KEY
    default_kl_weight = 0.0  # Duan et al. have no context KL

    def __init__(
        self,
        *,
        clip_epsilon: float = 0.2,
        entropy_coef: float = 0.01,
        critic_coef: float = 0.5,
        critic_loss: str = "l2",
        clip_value: float | None = None,
        normalize_reward: bool = False,
        gae_lambda: float = 0.95,
        normalize_advantage: bool = True,
        ppo_epochs: int = 2,
        num_minibatches: int = 4,
        episodes_per_trial: int = 1,
        num_envs: int = 1,
        parallel_envs: bool = False,
        normalize_inputs: bool = False,
        action_distribution: str = "tanh_normal",
        init_std: float = 1.0,
        skip_first_update: bool = False,
        head_activation: str = "relu",
        advantage_scope: str = "minibatch",
        advantage_cut: str = "trial",
        rollout_len: int | None = None,
        heads_read_observation: bool = True,
        context_relu: bool = False,
        head_observation_embedding: int | None = None,
        head_context_embedding: int | None = None,
    ):
        self.clip_epsilon = float(check(clip_epsilon, "clip_epsilon", "> 0", clip_epsilon > 0))
        self.entropy_coef = float(check(entropy_coef, "entropy_coef", ">= 0", entropy_coef >= 0))
        self.critic_coef = float(check(critic_coef, "critic_coef", ">= 0", critic_coef >= 0))
        self.critic_loss = one_of(critic_loss, "critic_loss", CRITIC_LOSSES)
        if clip_value is not None:
            number = isinstance(clip_value, int | float) and not isinstance(clip_value, bool)
            clip_value = float(check(clip_value, "clip_value", "None or a number > 0", number and clip_value > 0))
        self.clip_value = clip_value
        self.normalize_reward = bool(normalize_reward)
        self.gae_lambda = float(check(gae_lambda, "gae_lambda", "in [0, 1]", 0 <= gae_lambda <= 1))
        self.normalize_advantage = bool(normalize_advantage)
        self.ppo_epochs = positive_int(ppo_epochs, "ppo_epochs")
        self.num_minibatches = positive_int(num_minibatches, "num_minibatches")
        self.episodes_per_trial = positive_int(episodes_per_trial, "episodes_per_trial")
        self.num_envs = positive_int(num_envs, "num_envs")
        self.parallel_envs = bool(parallel_envs)
        self.normalize_inputs = bool(normalize_inputs)
        self.action_distribution = one_of(action_distribution, "action_distribution", ACTION_DISTRIBUTIONS)
        number = isinstance(init_std, int | float) and not isinstance(init_std, bool)
        self.init_std = float(check(init_std, "init_std", "a number > 0", number and init_std > 0))
        self.skip_first_update = bool(skip_first_update)
        self.head_activation = one_of(head_activation, "head_activation", HEAD_ACTIVATIONS)
        self.advantage_scope = one_of(advantage_scope, "advantage_scope", ADVANTAGE_SCOPES)
        self.advantage_cut = one_of(advantage_cut, "advantage_cut", ADVANTAGE_CUTS)
        if rollout_len is not None and advantage_cut != "rollout":
            raise ValueError(
                f"rollout_len={rollout_len!r} applies to advantage_cut='rollout' only (got advantage_cut="
                f"{advantage_cut!r}); leave it null"
            )
        self.rollout_len = positive_int_or_none(rollout_len, "rollout_len")
        self.heads_read_observation = bool(heads_read_observation)
        self.context_relu = bool(context_relu)
        if self.context_relu and self.normalize_inputs:
            raise ValueError(
                "context_relu=True is not supported with normalize_inputs=True: VariBAD takes the ReLU "
                "before its input normaliser, the library's heads would take it after"
            )
        if head_observation_embedding is not None and not self.heads_read_observation:
            raise ValueError(
                f"head_observation_embedding={head_observation_embedding!r} needs heads_read_observation=True "
                "(the heads read no observation to embed)"
            )
        self.head_observation_embedding = positive_int_or_none(head_observation_embedding, "head_observation_embedding")
        self.head_context_embedding = positive_int_or_none(head_context_embedding, "head_context_embedding")

    @classmethod
    def task_defaults(cls, options, task) -> dict:
        """``rollout_len=None`` with ``advantage_cut="rollout"`` becomes the task's rollout length.

        Raises:
            ValueError: ``advantage_cut="rollout"`` on a task that is not meta-RL (its episodes
                may end early, so rollouts have no fixed positions in a trial), or a
                ``rollout_len`` that does not divide the episode's length.

        Examples:
            >>> task = {"name": "HalfCheetahDir", "rollout_len": 200, "max_steps": 400, "meta": True}
            >>> RL2.task_defaults({"advantage_cut": "rollout", "rollout_len": None}, task)["rollout_len"]
            200
            >>> RL2.task_defaults({"advantage_cut": "trial", "rollout_len": None}, task)["rollout_len"] is None
            True
        """
        options = dict(options)
        if options.get("advantage_cut") != "rollout":
            return options
        if not task.get("meta", False):  # elsewhere an episode may end early: no fixed positions
            raise ValueError(
                f"algo.advantage_cut='rollout' needs the steps of a rollout: {task.get('name', 'this task')!r} "
                "is not a meta task, whose rollouts have a fixed length; use advantage_cut='trial'"
            )
        if options.get("rollout_len") is None:
            options["rollout_len"] = task["rollout_len"]
        every, steps = options["rollout_len"], task.get("max_steps")
        if isinstance(every, int) and every >= 1 and steps is not None and steps % every:
            raise ValueError(
                f"algo.rollout_len={every} does not divide the {steps} steps of an episode of "
                f"{task.get('name', 'this task')!r}: the rollouts' ends would not fall on the episode's"
            )
        return options

    def make_actor_head(
        self,
        observation_size: int,
        action_size: int,
        context_size: int,
        *,
        action_spec: TensorSpec,
        num_cells: Sequence[int] = (256, 256),
        observation_key: NestedKey = keys.OBSERVATION,
        context_key: NestedKey = ACTOR_CONTEXT,
    ) -> ProbabilisticActor:
        """MLP -> ``(loc, scale)`` -> the :attr:`action_distribution` (``TanhNormal`` over the
        box, or TorchRL's ``IndependentNormal`` with :class:`DiagGaussianParams`), writing
        ``action`` and its log-probability."""
        if self.action_distribution == "tanh_normal":
            out_size, out_map = 2 * action_size, NormalParamExtractor()
            dist_class, dist_kwargs = TanhNormal, {"low": action_spec.space.low, "high": action_spec.space.high}
        else:
            squash = self.action_distribution == "tanh_mean_normal"
            out_size, out_map = action_size, DiagGaussianParams(action_size, squash_mean=squash, init_std=self.init_std)
            dist_class, dist_kwargs = IndependentNormal, {"tanh_loc": False}  # the squash, if any, is out_map's
        activation = HEAD_ACTIVATIONS[self.head_activation]
        net = self._head_net(
            observation_size, context_size,
            lambda width: MLPHead(width, out_size, num_cells, out_map, activation=activation),
        )  # fmt: skip
        module = TensorDictModule(net, in_keys=[observation_key, context_key], out_keys=["loc", "scale"])
        return ProbabilisticActor(
            module,
            in_keys=["loc", "scale"],
            spec=action_spec,
            distribution_class=dist_class,
            distribution_kwargs=dist_kwargs,
            return_log_prob=True,
            log_prob_key=LOG_PROB_KEY,
        )

    def make_critic_head(
        self,
        observation_size: int,
        action_size: int,
        context_size: int,
        *,
        num_cells: Sequence[int] = (256, 256),
        observation_key: NestedKey = keys.OBSERVATION,
        context_key: NestedKey = CRITIC_CONTEXT,
    ) -> ValueOperator:
        """The value MLP on ``(observation, context)``, writing ``state_value``."""
        net = self._head_net(observation_size, context_size, lambda width: fp32_output(MLP(
            in_features=width, out_features=1, num_cells=list(num_cells),
            activation_class=HEAD_ACTIVATIONS[self.head_activation],
        )))  # fmt: skip
        return ValueOperator(net, in_keys=[observation_key, context_key], out_keys=[STATE_VALUE])

    def _head_net(self, observation_size: int, context_size: int, make_net) -> nn.Module:
        """A head's network on ``(observation, context)``: the inputs prepared as this algorithm's
        input options say (:func:`~torchrl_gruode.modules.head_inputs.head_inputs`), behind the
        input normaliser when ``normalize_inputs``."""
        net = head_inputs(
            observation_size, context_size, make_net, read_observation=self.heads_read_observation,
            context_relu=self.context_relu, observation_embedding=self.head_observation_embedding,
            context_embedding=self.head_context_embedding, activation=HEAD_ACTIVATIONS[self.head_activation],
        )  # fmt: skip
        return self._normalized(net, observation_size + context_size)

    def _normalized(self, net: nn.Module, in_features: int) -> nn.Module:
        """``net`` reading its inputs through running moments (:class:`~torchrl_gruode.modules.running_norm.NormalizedInputs`)
        with ``normalize_inputs``; else ``net``."""
        return NormalizedInputs(RunningNorm(in_features), net) if self.normalize_inputs else net

    def make_loss(
        self,
        actor_head: TensorDictModuleBase,
        critic_head: TensorDictModuleBase,
        actor_encoder: ContextEncoder,
        critic_encoder: ContextEncoder | None,
        *,
        action_spec: TensorSpec,
        **loss_options,
    ) -> RL2Loss:
        """:class:`RL2Loss` with this algorithm's PPO options (``target_encoders``, ``burn_in``: unused,
        RL2 has no targets and trains on whole trials)."""
        return RL2Loss(
            actor_head, critic_head, actor_encoder, critic_encoder, **self.ppo_loss_options(loss_options)
        )

    def ppo_loss_options(self, loss_options: dict) -> dict:
        """The keyword arguments of :class:`RL2Loss` from this algorithm's options and
        ``make_agent``'s ``loss_options`` (``gamma``, the context KL's)."""
        return dict(
            clip_epsilon=self.clip_epsilon, entropy_coef=self.entropy_coef,
            critic_coef=self.critic_coef, normalize_advantage=self.normalize_advantage,
            critic_loss=self.critic_loss, clip_value=self.clip_value, normalize_reward=self.normalize_reward,
            gamma=loss_options["gamma"], gae_lambda=self.gae_lambda,
            kl_weight=loss_options.get("kl_weight", 0.0), kl_prior=loss_options.get("kl_prior", "previous"),
            kl_reduction=loss_options.get("kl_reduction", "sum"), advantage_scope=self.advantage_scope,
            advantage_cut=self.advantage_cut, rollout_len=self.rollout_len,
        )  # fmt: skip

    def make_exploration_policy(
        self,
        encoders: list[ContextEncoder],
        actor_head: TensorDictModuleBase,
        policy: TensorDictModuleBase,
        *,
        action_spec: TensorSpec,
        device="cpu",
    ) -> TensorDictModuleBase:
        """:class:`RL2ActingPolicy`: samples and writes :attr:`log_prob_key` (the full policy's
        distribution, on the batch-1 fast path)."""
        net = actor_head.module[0].module
        return RL2ActingPolicy(encoders, net, policy, low=action_spec.space.low, high=action_spec.space.high,
                               distribution=self.action_distribution)  # fmt: skip

    def make_trial_buffer(self, trial_steps: int):
        """The buffer of past trials a model of the loss trains from (the on-policy loop stores
        every collected trial in it and checkpoints it), or None: RL2 trains on the fresh
        batch alone. On-policy VariBAD returns its VAE buffer
        (:class:`~torchrl_gruode.training.trial_buffer.TrialBuffer`).

        Examples:
            >>> RL2().make_trial_buffer(trial_steps=10) is None
            True
        """
        return None

    def model_batches(self, buffer) -> Iterable[TensorDictBase]:
        """The batches of the model's own updates after an iteration's PPO epochs, each stepped
        on ``loss.model_losses`` (:meth:`~torchrl_gruode.training.Updater.step_model`): none for RL2.

        Examples:
            >>> RL2().model_batches(None)
            []
        """
        return []

    def parameter_groups(self, loss: RL2Loss, encoders) -> dict[str, list[nn.Parameter]]:
        """``actor`` (policy head), ``critic`` (value head), ``encoders``.

        The heads' trainable tensors only: an input normaliser's moments (buffers) move by
        ``RL2Loss.update_input_norms``, not by the optimiser.
        """
        def trainable(params):
            return [p for p in params.values(True, True) if p.requires_grad]

        return {
            "actor": trainable(loss.ppo.actor_network_params),
            "critic": trainable(loss.ppo.critic_network_params),
            "encoders": [p for enc in encoders for p in enc.parameters()],
        }


# ------------------------------------------------------------------ config schema
# Imported here (not at the top): the schema imports this package's registry first.
from torchrl_gruode.training.schema import AlgoConfig, register_algo_config  # noqa: E402


def _option(name: str):
    """A ``make_agent`` field of the schema whose default is ``RL2``'s (stated once, in ``__init__``)."""
    default = inspect.signature(RL2.__init__).parameters[name].default
    return field(default=default, metadata={"agent": True})


@dataclass
class RL2Config(AlgoConfig):
    """RL2 (``algo=rl2``, ``conf/algo/rl2.yaml``): PPO and trial options, defaults ``RL2``'s.

    ``frames.per_batch`` frames are collected per iteration (from ``num_envs`` envs,
    reset at each iteration), then ``ppo_epochs x num_minibatches`` updates;
    ``frames.init_random``, ``updates_per_frame`` and ``buffer.*`` are not used.

    Examples:
        >>> cfg = RL2Config(episodes_per_trial=2)
        >>> cfg.name, cfg.episodes_per_trial, cfg.ppo_epochs, cfg.num_minibatches, cfg.advantage_cut
        ('rl2', 2, 2, 4, 'trial')
        >>> cfg.clip_epsilon == RL2().clip_epsilon  # the defaults are RL2's own
        True
    """

    name: str = field(default="rl2", metadata={"agent": "algo"})
    clip_epsilon: float = _option("clip_epsilon")
    entropy_coef: float = _option("entropy_coef")
    critic_coef: float = _option("critic_coef")
    critic_loss: str = _option("critic_loss")  # l2 | smooth_l1 (VariBAD's Huber)
    clip_value: Optional[float] = _option("clip_value")  # noqa: UP045 (null: no value clipping)
    normalize_reward: bool = _option("normalize_reward")  # GAE on rewards / std of the return
    gae_lambda: float = _option("gae_lambda")
    normalize_advantage: bool = _option("normalize_advantage")
    ppo_epochs: int = _option("ppo_epochs")
    num_minibatches: int = _option("num_minibatches")
    episodes_per_trial: int = _option("episodes_per_trial")  # 1: one episode (a meta task's rollouts)
    num_envs: int = _option("num_envs")  # > 1: a TorchRL SerialEnv (or ParallelEnv)
    parallel_envs: bool = _option("parallel_envs")
    normalize_inputs: bool = _option("normalize_inputs")  # the heads read (o, context) over running moments
    action_distribution: str = _option("action_distribution")  # tanh_normal | normal | tanh_mean_normal
    init_std: float = _option("init_std")  # of normal and tanh_mean_normal
    skip_first_update: bool = _option("skip_first_update")  # the first batch only collects (VariBAD's)
    head_activation: str = _option("head_activation")  # relu | tanh (VariBAD's PPO policies)
    advantage_scope: str = _option("advantage_scope")  # minibatch | batch (VariBAD's)
    advantage_cut: str = _option("advantage_cut")  # trial | rollout (VariBAD's time limit per rollout)
    rollout_len: Optional[int] = _option("rollout_len")  # noqa: UP045 (null: the task's, for advantage_cut=rollout)
    heads_read_observation: bool = _option("heads_read_observation")  # false: the context alone (VariBAD's RL2)
    context_relu: bool = _option("context_relu")  # relu of the context (VariBAD's add_nonlinearity_to_latent)
    head_observation_embedding: Optional[int] = _option("head_observation_embedding")  # noqa: UP045 (a Linear + activation)
    head_context_embedding: Optional[int] = _option("head_context_embedding")  # noqa: UP045 (a Linear + activation)


register_algo_config(RL2Config)
