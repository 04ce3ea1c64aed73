"""On-policy VariBAD (Zintgraf et al. 2020): PPO on the observation and a belief trained by the ELBO only.

VariBAD's own setting (its off-policy variant, BOReL, is ``algo=varibad``): one
recurrent encoder of the trajectory (any registered core; ``gru`` in VariBAD) gives
the belief ``q(m | tau_:t)`` as its Gaussian context; PPO's actor and value heads read
``(observation, belief mean, belief log-variance)`` (the encoder's ``features="params"``),
**detached**, so the RL loss does not train the encoder (VariBAD's default,
``rlloss_through_encoder=False``); the ELBO of
:class:`~torchrl_gruode.objectives.varibad.BeliefDecoding` (reward decoder, optionally a
state decoder) and the KL of each belief to the previous one (``N(0, I)`` at a trial
start; ``loss.kl_weight``, ``loss.kl_prior``) train the encoder and the decoders.

It is RL2's machinery with that belief (:class:`~torchrl_gruode.algorithms.rl2.RL2`:
the trial, ``TrialEnv``, the acting policy writing ``log pi``, TorchRL's ``ClipPPOLoss``
and ``GAE``, the on-policy loop of :mod:`torchrl_gruode.training.on_policy`), so the
belief is carried across the episodes of a trial and reset between trials (``is_init``).

What differs from VariBAD's own code, and why:

* none in the VAE's schedule, by default: as VariBAD's code (``size_vae_buffer``,
  ``vae_batch_num_trajs``, ``num_vae_updates``; its HalfCheetahDir values 10000, 10 and 1) every
  collected trial joins a buffer of past trials
  (:class:`~torchrl_gruode.training.trial_buffer.TrialBuffer`, the oldest overwritten), and
  after each iteration's PPO epochs the encoder and decoders take ``num_vae_updates`` steps of
  the ELBO, each on ``vae_batch_num_trajs`` trials drawn from it without replacement; the PPO
  minibatches then read only the belief the policy acted on (no encoder pass).
  ``size_vae_buffer=0`` instead computes the ELBO at every PPO update, on the minibatch's
  fresh trials (one backward with the PPO terms; the roles' gradients are disjoint). Either
  way the PPO terms read the belief the policy acted on, as VariBAD's (its stored latents):
  :meth:`VariBADPPOLoss.advantages` encodes the collected batch once, before its updates,
  into :data:`BELIEF_AT_COLLECTION`, so the encoder's updates never change the policy's input
  under PPO's ratio;
* the policy's and the value's inputs ``(observation, belief)`` are normalised by running
  moments (``normalize_inputs``, on by default: VariBAD's ``norm_state_for_policy`` and
  ``norm_latent_for_policy``), merged from each collected batch before its epochs, the
  collected actions then scored again under the new moments so PPO's ratio starts at 1, as
  VariBAD's ``update_rms`` and ``before_update`` (RL2's
  :meth:`~torchrl_gruode.algorithms.rl2.RL2Loss.update_input_norms`);
* every collected step carries its next observation and reward, so every transition of
  a trial is decoded, its last one too (the off-policy windows store each observation
  once and drop the last transition). Where a trial chains episodes (the meta tasks'
  rollouts, ``episodes_per_trial > 1``), the next observation of an episode's last step
  is the next episode's first one, as the encoder sees it;
* the first belief has seen the first observation (the encoder reads
  ``(o_t, a_{t-1}, r_t)``), as in ``algo=varibad``.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import ClassVar, List, Optional  # noqa: UP035 (OmegaConf reads typing's)

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn
from torchrl.data import TensorSpec

from torchrl_gruode import keys
from torchrl_gruode.algorithms.base import register_algorithm
from torchrl_gruode.algorithms.rl2 import MINIBATCHES_OF, RL2, RL2Config, RL2Loss
from torchrl_gruode.algorithms.varibad import VariBAD
from torchrl_gruode.argcheck import one_of, positive_int, positive_int_or_none
from torchrl_gruode.modules.encoders import ContextEncoder
from torchrl_gruode.objectives.recurrent import slice_mask
from torchrl_gruode.objectives.varibad import BeliefDecoding, TransitionDecoder
from torchrl_gruode.training.trial_buffer import TrialBuffer

__all__ = ["BELIEF_AT_COLLECTION", "ELBO_OPTIONS", "VariBADPPO", "VariBADPPOConfig", "VariBADPPOLoss"]

#: The belief's features with the encoder the batch was collected with (before its updates):
#: what the PPO terms read.
BELIEF_AT_COLLECTION = "belief_at_collection"

#: VariBAD's ELBO options (those of ``algo=varibad`` but SAC's ``alpha_init`` and its off-policy
#: schedule ``vae_updates_per_batch``; the on-policy one is ``size_vae_buffer`` and co.), same names and defaults.
ELBO_OPTIONS = tuple(name for name in VariBAD.option_names() if name not in ("alpha_init", "fixed_alpha", "vae_updates_per_batch"))

_RL2 = inspect.signature(RL2.__init__).parameters
_VARIBAD = inspect.signature(VariBAD.__init__).parameters


class VariBADPPOLoss(BeliefDecoding, RL2Loss):
    """PPO on ``(observation, detached belief)`` plus VariBAD's ELBO on the belief encoder.

    One pass of the belief encoder over a minibatch of whole trials ``[trials, time]``
    (padded where ``("collector", "mask")`` is False): its features, detached, feed
    :class:`~torchrl_gruode.algorithms.rl2.RL2Loss`'s PPO terms (``loss_objective``,
    ``loss_critic``, ``loss_entropy``); its ``loc``/``scale`` feed the ELBO:
    ``loss_kl_belief`` (``kl_weight`` times ``kl_belief``, present when ``kl_weight > 0``)
    and :meth:`~torchrl_gruode.objectives.varibad.BeliefDecoding.decode_beliefs`'s
    ``loss_reward_reconstruction`` (and ``loss_state_reconstruction``), every real step's
    transition ``(s_t, a_t, r_{t+1}, s_{t+1})`` decoded by every belief of its trial
    (``decode_only_past``: by the later ones). :meth:`advantages` is RL2's (the value
    head on the belief).

    Args:
        actor_head, value_head: RL2's heads (on the observation and the belief).
        belief_encoder: the :class:`~torchrl_gruode.modules.ContextEncoder` of the belief.

    Keyword Args:
        reward_decoder, state_decoder, rew_loss_coeff, state_loss_coeff, input_prev_state,
            input_action, decode_only_past, sample_latent, subsample_elbos, subsample_decodes,
            avg_reconstruction_terms, rescale_subsample: the reconstruction terms, as :class:`~torchrl_gruode.objectives.VariBADLoss`.
        elbo_with_rl: True (default): the ELBO terms join every PPO minibatch's. False: they
            are stepped apart (:meth:`model_losses`, on past trials); ``VariBADPPO`` passes
            False with a VAE buffer (``size_vae_buffer > 0``, its default).
        ppo_options: :class:`~torchrl_gruode.algorithms.rl2.RL2Loss`'s (``clip_epsilon``,
            ``gamma``, ``kl_weight``, ...).

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> loss = make_agent(2, 2, algo="varibad_ppo", encoder="gru", hidden_size=8, context_size=3).loss
        >>> type(loss.ppo).__name__, loss.shared_encoder, loss.elbo_with_rl, loss.trial_keys[:2]
        ('ClipPPOLoss', True, False, (('next', 'observation'), ('next', 'reward')))
    """

    #: The ELBO decodes each step's ``(s_{t+1}, r_{t+1})``, PPO reads the belief acted on: the
    #: on-policy loop keeps them.
    trial_keys = (("next", keys.OBSERVATION), ("next", keys.REWARD), BELIEF_AT_COLLECTION)

    def __init__(
        self,
        actor_head: TensorDictModuleBase,
        value_head: TensorDictModuleBase,
        belief_encoder: ContextEncoder,
        *,
        reward_decoder: TransitionDecoder,
        state_decoder: TransitionDecoder | None = None,
        rew_loss_coeff: float = 1.0,
        state_loss_coeff: float = 1.0,
        input_prev_state: bool = False,
        input_action: bool = False,
        decode_only_past: bool = False,
        sample_latent: bool = True,
        subsample_elbos: int | None = None,
        subsample_decodes: int | None = None,
        avg_reconstruction_terms: bool = False,
        rescale_subsample: bool = False,
        elbo_with_rl: bool = True,
        tbptt: int | None = None,
        **ppo_options,
    ):
        super().__init__(actor_head, value_head, belief_encoder, None, **ppo_options)
        #: the ELBO's encoder pass backpropagates through chunks of this many transitions (None: whole trials)
        self.tbptt = positive_int_or_none(tbptt, "tbptt")
        #: False: :meth:`losses` holds the PPO terms only (the off-policy VariBADLoss's switch)
        self.elbo_with_rl = bool(elbo_with_rl)
        self._init_decoding(
            reward_decoder=reward_decoder, state_decoder=state_decoder, rew_loss_coeff=rew_loss_coeff,
            state_loss_coeff=state_loss_coeff, input_prev_state=input_prev_state,
            input_action=input_action, decode_only_past=decode_only_past, sample_latent=sample_latent,
            subsample_elbos=subsample_elbos, subsample_decodes=subsample_decodes,
            avg_reconstruction_terms=avg_reconstruction_terms, rescale_subsample=rescale_subsample,
        )  # fmt: skip

    @property
    def belief_encoder(self) -> ContextEncoder:
        """The one encoder: the belief (actor and critic read it)."""
        return self.actor_encoder

    def keep_collected_features(self, rows: TensorDictBase, features) -> None:
        """:meth:`advantages` keeps the belief's features over the collected rows, with the
        encoder as it acted, detached: :data:`BELIEF_AT_COLLECTION`."""
        rows.set(BELIEF_AT_COLLECTION, features.detach())

    def losses(self, batch: TensorDictBase, *, actor: bool = True) -> TensorDictBase:
        """The PPO terms on the detached belief (and, with :attr:`elbo_with_rl`, the ELBO
        terms) of a minibatch of trials.

        ``batch`` is RL2's (see :meth:`~torchrl_gruode.algorithms.rl2.RL2Loss.losses`) with
        each step's ``("next", "observation")`` and ``("next", "reward")``, and the belief
        acted on (:data:`BELIEF_AT_COLLECTION`, written by :meth:`advantages`; without it, the
        current encoder's, detached).
        """
        mask = slice_mask(batch)
        acted = batch.get(BELIEF_AT_COLLECTION, None)
        if not self.elbo_with_rl:  # the ELBO steps apart (model_losses): no encoder pass with gradients
            if acted is None:
                with torch.no_grad():
                    acted = self.belief_encoder.encode(batch, valid=mask).features
            return TensorDict(self.ppo_terms(batch, mask, acted, acted), batch_size=[])
        belief = self._elbo_pass(batch, mask)
        features = belief.features.detach() if acted is None else acted  # no RL gradient to the encoder
        terms = self.ppo_terms(batch, mask, features, features)
        terms.update(self.elbo_terms(batch, mask, belief))
        return TensorDict(terms, batch_size=[])

    @property
    def model_keys(self) -> list:
        """What :meth:`model_losses` reads of each step: the belief encoder's inputs, the action,
        the next observation and reward (what the VAE's trial buffer stores)."""
        enc = self.belief_encoder
        inputs = [k for k in enc.in_keys if k not in enc.state_keys]
        return list(dict.fromkeys([*inputs, keys.OBSERVATION, keys.IS_INIT, keys.ACTION, *self.trial_keys[:2]]))

    def model_losses(self, batch: TensorDictBase, **_) -> dict[str, Tensor]:
        """The ELBO terms of trials drawn from the VAE's buffer (VariBAD's ``compute_vae_loss``):
        one pass of the belief encoder from each trial's start, :meth:`elbo_terms`.

        Examples:
            >>> import torch
            >>> from torchrl_gruode.agents import make_agent
            >>> from torchrl_gruode.training.on_policy import make_trial_env
            >>> agent = make_agent(3, 2, algo="varibad_ppo", encoder="gru", hidden_size=8)
            >>> trials = make_trial_env("SemiCircle", seed=0, agent=agent).rollout(20).unsqueeze(0)
            >>> _ = trials.set(("collector", "mask"), torch.ones(1, 20, dtype=torch.bool))
            >>> sorted(agent.loss.model_losses(trials))
            ['kl_belief', 'loss_kl_belief', 'loss_reward_reconstruction', 'reward_nll']
        """
        mask = slice_mask(batch)
        return self.elbo_terms(batch, mask, self._elbo_pass(batch, mask))

    def _elbo_pass(self, batch: TensorDictBase, mask: Tensor):
        """The belief encoder over whole trials, for the ELBO: with :attr:`tbptt`, in VariBAD's
        chunks of ``tbptt`` transitions (the first chunk holds step 0 too: ``detach_first``)."""
        if self.tbptt is None:
            return self.belief_encoder.encode(batch, valid=mask)
        return self.belief_encoder.encode(batch, valid=mask, detach_every=self.tbptt, detach_first=self.tbptt + 1)

    def elbo_terms(self, batch: TensorDictBase, mask: Tensor, belief) -> dict[str, Tensor]:
        """``loss_kl_belief`` (``kl_weight`` times ``kl_belief``, with ``kl_weight > 0``) and
        :meth:`~torchrl_gruode.objectives.varibad.BeliefDecoding.decode_beliefs`'s reconstruction
        terms, every real step's transition decoded by the beliefs of its trial."""
        terms = {}
        if self.kl_weight > 0:
            kl = self.kl_terms(batch, mask, {"belief": belief})
            terms.update(loss_kl_belief=kl["loss_kl_belief"], kl_belief=kl["kl_belief"])
        terms.update(
            self.decode_beliefs(
                belief.loc, belief.scale, observation=batch.get(keys.OBSERVATION),
                action=batch.get(keys.ACTION), next_observation=batch.get(("next", keys.OBSERVATION)),
                next_reward=batch.get(("next", keys.REWARD)), mask=mask, is_init=batch.get(keys.IS_INIT),
                reduction=self.kl.reduction, transitions=mask,
            )  # fmt: skip
        )
        return terms


@register_algorithm("varibad_ppo")
class VariBADPPO(RL2):
    """On-policy VariBAD: RL2's PPO and trials on ``(observation, detached belief)``, the belief
    and decoders trained by the ELBO (:class:`VariBADPPOLoss`).

    The agent has one encoder (the belief; :attr:`single_encoder`). Options: RL2's
    (:class:`~torchrl_gruode.algorithms.rl2.RL2`, the PPO, trial and env options, its
    defaults) and VariBAD's ELBO options (:data:`ELBO_OPTIONS`, as
    :class:`~torchrl_gruode.algorithms.varibad.VariBAD`, its defaults and checks). Parameter
    groups: ``actor``, ``critic`` (the value head), ``encoders``, ``decoder`` (at
    ``optim.decoder_lr``). ``minibatches_of``: PPO's minibatches are random groups of whole
    trials (``"trials"``, default, as RL2) or of single steps (``"steps"``: VariBAD's
    ``feed_forward_generator``; the heads read the beliefs stored at collection, so no
    encoder runs in a PPO step; needs ``size_vae_buffer > 0``, the ELBO stepped apart).
    ``tbptt``: None (default) or the ELBO's truncated backpropagation through time, the belief
    encoder run in chunks of that many steps with the state between them detached (VariBAD's
    ``tbptt_stepsize``, 50 in its HalfCheetahDir config; the values are the same).

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> agent = make_agent(2, 2, algo="varibad_ppo", encoder="gruode", hidden_size=8,
        ...                    reward_decoder_layers=(16,), decode_state=True)
        >>> len(agent.encoders), agent.training, sorted(agent.parameter_groups())
        (1, 'on_policy_rollouts', ['actor', 'critic', 'decoder', 'encoders'])
        >>> VariBADPPO(rew_pred_type="categorical")
        Traceback (most recent call last):
        ...
        ValueError: rew_pred_type='categorical' is not a prediction type; choose one of ('deterministic', 'gaussian')
        >>> VariBADPPO(ppo_epochs=0)
        Traceback (most recent call last):
        ...
        ValueError: ppo_epochs must be an int >= 1, got ppo_epochs=0
    """

    #: One encoder for actor and critic: the belief (``make_agent`` then shares it).
    single_encoder: ClassVar[bool] = True
    #: the ELBO's KL weight by default (RL2's is 0: VariBAD's KL is part of its ELBO)
    default_kl_weight: ClassVar[float] = 0.5

    def __init__(
        self,
        *,
        clip_epsilon: float = _RL2["clip_epsilon"].default,
        entropy_coef: float = _RL2["entropy_coef"].default,
        critic_coef: float = _RL2["critic_coef"].default,
        critic_loss: str = _RL2["critic_loss"].default,
        clip_value: float | None = _RL2["clip_value"].default,
        normalize_reward: bool = _RL2["normalize_reward"].default,
        gae_lambda: float = _RL2["gae_lambda"].default,
        normalize_advantage: bool = _RL2["normalize_advantage"].default,
        ppo_epochs: int = _RL2["ppo_epochs"].default,
        num_minibatches: int = _RL2["num_minibatches"].default,
        episodes_per_trial: int = _RL2["episodes_per_trial"].default,
        num_envs: int = _RL2["num_envs"].default,
        parallel_envs: bool = _RL2["parallel_envs"].default,
        normalize_inputs: bool = True,
        action_distribution: str = _RL2["action_distribution"].default,
        init_std: float = _RL2["init_std"].default,
        skip_first_update: bool = _RL2["skip_first_update"].default,
        head_activation: str = _RL2["head_activation"].default,
        advantage_scope: str = _RL2["advantage_scope"].default,
        advantage_cut: str = _RL2["advantage_cut"].default,
        rollout_len: int | None = _RL2["rollout_len"].default,
        heads_read_observation: bool = _RL2["heads_read_observation"].default,
        context_relu: bool = _RL2["context_relu"].default,
        head_observation_embedding: int | None = _RL2["head_observation_embedding"].default,
        head_context_embedding: int | None = _RL2["head_context_embedding"].default,
        reward_decoder_layers: Sequence[int] = _VARIBAD["reward_decoder_layers"].default,
        rew_pred_type: str = _VARIBAD["rew_pred_type"].default,
        rew_loss_coeff: float = _VARIBAD["rew_loss_coeff"].default,
        input_prev_state: bool = _VARIBAD["input_prev_state"].default,
        input_action: bool = _VARIBAD["input_action"].default,
        decode_state: bool = _VARIBAD["decode_state"].default,
        state_decoder_layers: Sequence[int] = _VARIBAD["state_decoder_layers"].default,
        state_pred_type: str = _VARIBAD["state_pred_type"].default,
        state_loss_coeff: float = _VARIBAD["state_loss_coeff"].default,
        decode_only_past: bool = _VARIBAD["decode_only_past"].default,
        sample_latent: bool = _VARIBAD["sample_latent"].default,
        subsample_elbos: int | None = _VARIBAD["subsample_elbos"].default,
        subsample_decodes: int | None = _VARIBAD["subsample_decodes"].default,
        avg_reconstruction_terms: bool = _VARIBAD["avg_reconstruction_terms"].default,
        rescale_subsample: bool = _VARIBAD["rescale_subsample"].default,
        size_vae_buffer: int = 10000,
        vae_batch_num_trajs: int = 10,
        num_vae_updates: int = 1,
        minibatches_of: str = "trials",
        tbptt: int | None = None,
    ):
        super().__init__(
            clip_epsilon=clip_epsilon, entropy_coef=entropy_coef, critic_coef=critic_coef,
            critic_loss=critic_loss, clip_value=clip_value, normalize_reward=normalize_reward,
            gae_lambda=gae_lambda, normalize_advantage=normalize_advantage, ppo_epochs=ppo_epochs,
            num_minibatches=num_minibatches, episodes_per_trial=episodes_per_trial, num_envs=num_envs,
            parallel_envs=parallel_envs, normalize_inputs=normalize_inputs,
            action_distribution=action_distribution, init_std=init_std, skip_first_update=skip_first_update,
            head_activation=head_activation, advantage_scope=advantage_scope,
            advantage_cut=advantage_cut, rollout_len=rollout_len, heads_read_observation=heads_read_observation,
            context_relu=context_relu, head_observation_embedding=head_observation_embedding,
            head_context_embedding=head_context_embedding,
        )  # fmt: skip
        if not (isinstance(size_vae_buffer, int) and not isinstance(size_vae_buffer, bool) and size_vae_buffer >= 0):
            raise ValueError(
                f"size_vae_buffer must be an int >= 0 (trials kept; 0: the ELBO on each PPO minibatch), "
                f"got size_vae_buffer={size_vae_buffer!r}"
            )
        self.size_vae_buffer = size_vae_buffer
        self.vae_batch_num_trajs = positive_int(vae_batch_num_trajs, "vae_batch_num_trajs")
        self.num_vae_updates = positive_int(num_vae_updates, "num_vae_updates")
        self.minibatches_of = one_of(minibatches_of, "minibatches_of", MINIBATCHES_OF)
        if minibatches_of == "steps" and size_vae_buffer == 0:
            raise ValueError(
                "minibatches_of='steps' needs size_vae_buffer > 0: with size_vae_buffer=0 the ELBO steps with "
                "each PPO minibatch and reads whole trials"
            )
        self.tbptt = positive_int_or_none(tbptt, "tbptt")
        arguments = locals()
        elbo = {name: arguments[name] for name in ELBO_OPTIONS}
        # VariBAD's checks and normalisation of its ELBO options; its decoders are built from them
        self._elbo = VariBAD(**elbo)
        for name in ELBO_OPTIONS:
            setattr(self, name, getattr(self._elbo, name))

    def make_loss(
        self,
        actor_head: TensorDictModuleBase,
        critic_head: TensorDictModuleBase,
        actor_encoder: ContextEncoder,
        critic_encoder: ContextEncoder | None,
        *,
        action_spec: TensorSpec,
        **loss_options,
    ) -> VariBADPPOLoss:
        """:class:`VariBADPPOLoss` on the belief encoder ``actor_encoder``, with VariBAD's decoders.

        Raises:
            ValueError: a separate ``critic_encoder`` (VariBAD has one belief).
        """
        self.check_one_encoder(actor_encoder, critic_encoder, "keeps one belief encoder that actor and critic read")
        if self.tbptt is not None and actor_encoder.is_recurrent and actor_encoder.initial_state == "stored":
            raise ValueError(
                f"tbptt={self.tbptt} needs the belief encoder's initial_state='zero' (whole trials from their "
                "start), got initial_state='stored'"
            )
        reward_decoder, state_decoder = self._elbo.make_decoders(actor_encoder, action_spec.shape[-1])
        reconstruction = {name: getattr(self, name) for name in ELBO_OPTIONS if name in _LOSS_OPTIONS}
        loss = VariBADPPOLoss(
            actor_head, critic_head, actor_encoder, reward_decoder=reward_decoder,
            state_decoder=state_decoder, elbo_with_rl=self.size_vae_buffer == 0, tbptt=self.tbptt, **reconstruction,
            **self.ppo_loss_options(loss_options),
        )  # fmt: skip
        return loss

    def make_trial_buffer(self, trial_steps: int) -> TrialBuffer | None:
        """VariBAD's VAE buffer: the last ``size_vae_buffer`` trials (None when it is 0: the ELBO
        then steps with each PPO minibatch).

        Examples:
            >>> len(VariBADPPO(size_vae_buffer=50).make_trial_buffer(trial_steps=120)), VariBADPPO(size_vae_buffer=0).make_trial_buffer(120)
            (0, None)
        """
        return TrialBuffer(self.size_vae_buffer, trial_steps=trial_steps) if self.size_vae_buffer else None

    def model_batches(self, buffer: TrialBuffer | None) -> Iterable[TensorDictBase]:
        """``num_vae_updates`` batches of ``vae_batch_num_trajs`` trials of the buffer (each drawn
        without replacement; fewer trials while it holds fewer), drawn one by one as the
        loop steps: VariBAD's VAE updates after the PPO epochs.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> algo = VariBADPPO(size_vae_buffer=8, vae_batch_num_trajs=3, num_vae_updates=2)
            >>> buffer = algo.make_trial_buffer(trial_steps=4)
            >>> _ = buffer.extend_trials(TensorDict({("collector", "mask"): torch.ones(5, 4, dtype=torch.bool)}, [5, 4]))
            >>> [batch.shape[0] for batch in algo.model_batches(buffer)]
            [3, 3]
        """
        if buffer is None or len(buffer) == 0:
            return []
        return (buffer.sample_trials(self.vae_batch_num_trajs) for _ in range(self.num_vae_updates))

    def parameter_groups(self, loss: VariBADPPOLoss, encoders) -> dict[str, list[nn.Parameter]]:
        """RL2's groups (``actor``, ``critic``, ``encoders``) and ``decoder``."""
        groups = super().parameter_groups(loss, encoders)
        groups["decoder"] = loss.decoder_parameters()
        return groups


#: The ELBO options the loss takes (the others shape the decoders).
_LOSS_OPTIONS = tuple(inspect.signature(VariBADPPOLoss.__init__).parameters)


# ------------------------------------------------------------------ config schema
def _option(name: str, *, factory: bool = False):
    """A ``make_agent`` field of the schema whose default is ``VariBADPPO``'s (stated in ``__init__``)."""
    default = inspect.signature(VariBADPPO.__init__).parameters[name].default
    if factory:
        return field(default_factory=lambda: default, metadata={"agent": True})
    return field(default=default, metadata={"agent": True})


@dataclass
class VariBADPPOConfig(RL2Config):
    """On-policy VariBAD (``algo=varibad_ppo``, ``conf/algo/varibad_ppo.yaml``): RL2's PPO and trial
    options and VariBAD's ELBO options, defaults ``VariBADPPO``'s (its KL weight is
    ``loss.kl_weight``, VariBAD's 0.1 on HalfCheetahDir and 1.0 on its point robot; the decoders' rate ``optim.decoder_lr``).

    Examples:
        >>> cfg = VariBADPPOConfig(tbptt=50)
        >>> cfg.name, cfg.normalize_inputs, cfg.reward_decoder_layers, cfg.tbptt, isinstance(cfg, RL2Config)
        ('varibad_ppo', True, (64, 32), 50, True)
    """

    name: str = field(default="varibad_ppo", metadata={"agent": "algo"})
    normalize_inputs: bool = _option("normalize_inputs")  # VariBAD's norm_state/latent_for_policy: on
    reward_decoder_layers: List[int] = _option("reward_decoder_layers", factory=True)  # noqa: UP006
    rew_pred_type: str = _option("rew_pred_type")  # deterministic | gaussian
    rew_loss_coeff: float = _option("rew_loss_coeff")
    input_prev_state: bool = _option("input_prev_state")  # the reward decoder reads s_t
    input_action: bool = _option("input_action")  # and a_t
    decode_state: bool = _option("decode_state")  # p(s_{t+1} | s_t, a_t, m)
    state_decoder_layers: List[int] = _option("state_decoder_layers", factory=True)  # noqa: UP006
    state_pred_type: str = _option("state_pred_type")
    state_loss_coeff: float = _option("state_loss_coeff")
    decode_only_past: bool = _option("decode_only_past")
    sample_latent: bool = _option("sample_latent")  # False: decode the belief's mean
    subsample_elbos: Optional[int] = _option("subsample_elbos")  # noqa: UP045
    subsample_decodes: Optional[int] = _option("subsample_decodes")  # noqa: UP045
    avg_reconstruction_terms: bool = _option("avg_reconstruction_terms")  # mean over decodes
    rescale_subsample: bool = _option("rescale_subsample")  # subsampled sums scaled to the full
    size_vae_buffer: int = _option("size_vae_buffer")  # trials kept for the VAE; 0: ELBO per PPO minibatch
    vae_batch_num_trajs: int = _option("vae_batch_num_trajs")  # trials per VAE update
    minibatches_of: str = _option("minibatches_of")  # trials | steps (VariBAD's single-step minibatches)
    tbptt: Optional[int] = _option("tbptt")  # noqa: UP045 (the ELBO's truncated BPTT, in steps; null: none)
    num_vae_updates: int = _option("num_vae_updates")  # VAE updates per iteration, after the PPO epochs


# Imported here as in rl2.py: the schema imports this package's registry first.
from torchrl_gruode.training.schema import register_algo_config  # noqa: E402

register_algo_config(VariBADPPOConfig)
