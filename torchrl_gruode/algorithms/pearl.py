"""PEARL (Rakelly et al. 2019): SAC on ``(observation, z)`` with a permutation-invariant context encoder.

The agent's one encoder is PEARL's
(:class:`~torchrl_gruode.modules.pearl_context.PEARLContextEncoder`, built by
:meth:`PEARL.make_encoder` in place of the library's recurrent ``ContextEncoder``): a
Gaussian factor per transition ``(o, a, r, o')``, the posterior ``q(z | c)`` their
product. The loss (:class:`~torchrl_gruode.objectives.pearl.PEARLLoss`) is SAC on
``z ~ q(z | c)`` plus ``kl_lambda * KL(q(z | c) || N(0, I))``; the critic's gradient
trains the encoder, the actor's does not (``z`` detached).

Where the context comes from, and why. PEARL draws a task's context from that task's
recent transitions, apart from its RL batch: its encoder buffer of the task holds the
task's last collection, and the context is drawn from it with replacement. Here the
meta-RL envs write the task's index (:data:`~torchrl_gruode.keys.TASK_ID`) at each step
and a new episode draws a task of the training set (:mod:`torchrl_gruode.envs.meta`); the
replay buffer keeps it. In training (``context_from="task"``, the default), the context of
a sampled slice is ``context_transitions`` draws, with replacement, from the
transitions of the most recent stored episode of the slice's task, at most its
``context_window`` newest (:class:`~torchrl_gruode.training.task_context.TaskContextSampler`;
400, the size of PEARL's encoder buffer in its defaults: ``num_steps_prior`` 400 and
``num_steps_posterior`` 0; PEARL clears a task's encoder buffer at each collection of the
task, and one collection of a task is one episode here), which may be another episode of
the task than the slice's. ``context_from="slice"`` takes them from the slice itself instead: a subset of
``context_transitions`` of its transitions (the whole episode with
``buffer.slice_len=-1``), for tasks that write no task index. While acting, ``z`` is
drawn from the prior at the episode start and then from the posterior of the transitions
collected so far in the episode, every ``resample_every`` steps (posterior sampling):
the episode is the trial, as in the protocol of the code the paper runs, where PEARL's
``collect_data`` infers from the task's encoder buffer of the current collection. PEARL
holds ``z`` for a
trajectory and infers the posterior again between trajectories (its ``collect_paths``), so
by default (``resample_every=None``) the recipes set ``resample_every`` to the task's rollout
length (:meth:`PEARL.task_defaults`: 60 on SemiCircle, whose episode is 2 rollouts: the
first acts on a prior draw, the second on a posterior draw given the first; on Wind's one
rollout of 75 steps every episode acts on a prior draw, as PEARL's first trajectory of a
task does). The
evaluation policy draws ``z`` the same way and acts deterministically
(``tanh(loc)``), as PEARL's evaluation samples ``z`` and takes the policy's mean.
The transition that ends a rollout has the rollout's last observation as its ``o'``
(``rollout_boundary="last"``, the default; ``"reset"``: the next rollout's first) and the
next transition starts from it; on a task of several rollouts that observation carries the
rollout flag (:mod:`torchrl_gruode.envs.meta`), so the encoder can tell the jump back to
the start from a move.

What the encoder options of the recipes (``encoder.*``: core, sizes, embeddings) and the
context KL options (``loss.kl_weight``, ``kl_prior``, ``kl_reduction``,
``target_encoders``) set does not apply: PEARL's encoder and KL have their own options
here (``algo.latent_size``, ``algo.encoder_layers``, ``algo.kl_lambda``, ...).
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar, List, Optional  # noqa: UP035 (OmegaConf reads these at runtime)

from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec

from torchrl_gruode import keys
from torchrl_gruode.algorithms.base import register_algorithm
from torchrl_gruode.algorithms.sac import SAC
from torchrl_gruode.modules.pearl_context import PEARLContextEncoder
from torchrl_gruode.objectives.pearl import PEARLLoss, check_context_transitions

__all__ = ["CONTEXT_SOURCES", "PEARL", "PEARLConfig"]

#: Where a training slice's context comes from (``PEARL(context_from=...)``).
CONTEXT_SOURCES = ("task", "slice")


@register_algorithm("pearl")
class PEARL(SAC):
    """PEARL: SAC with a product-of-Gaussians context encoder, posterior sampling of ``z``.

    One encoder (:attr:`single_encoder`), PEARL's, which actor and critic both read.
    Parameter groups: SAC's (``actor``, ``critic``, ``encoders``: the context encoder,
    PEARL's ``context_lr`` is ``optim.encoder_lr``; ``alpha``). Defaults are PEARL's
    (its ``default.py``), except ``next_obs_in_context`` and ``resample_every`` (see
    the module's docstring).

    Keyword Args:
        alpha_init: SAC's initial entropy coefficient (tuned, as SAC here, unless
            ``fixed_alpha``; PEARL's code fixes it at 1 and scales the rewards by ``reward_scale``).
        fixed_alpha: keep the entropy coefficient at ``alpha_init`` (PEARL's SAC: 1 with
            ``reward_scale`` 5, an entropy weight of 1/5 in the rewards' units); False (default):
            tuned towards the target entropy, as every SAC arm of the library.
        reward_scale: the critic's target reads ``reward_scale * r`` (PEARL's
            ``reward_scale``: 5); the context reads ``r`` as stored. Since the squared TD
            errors grow as its square, it sets how much the KL weighs against the critic's
            loss: ``kl_lambda / reward_scale**2`` in the rewards' own units.
        context_from: where a training slice's context comes from: ``"task"`` (the recent
            transitions of its task in the replay buffer, PEARL's; the env must write
            :data:`~torchrl_gruode.keys.TASK_ID`, as the meta-RL tasks do) or ``"slice"``
            (the slice's own transitions).
        context_window: with ``context_from="task"``, the context is drawn from the task's
            most recent stored episode, at most its ``context_window`` newest transitions
            (PEARL's encoder buffer: 400).
        latent_size: dimensions of ``z`` (PEARL: 5).
        encoder_layers: hidden sizes of the per-transition MLP (PEARL: ``[200, 200, 200]``).
        next_obs_in_context: a transition is ``(o, a, r, o')`` (False: ``(o, a, r)``,
            PEARL's ``use_next_obs_in_context=False``).
        kl_lambda: weight of ``KL(q(z | c) || N(0, I))`` (PEARL: 0.1).
        context_transitions: transitions in a slice's context (PEARL's
            ``embedding_batch_size``: 64); None: all of them (of the window or the slice).
        meta_batch: the KL is the mean over slices times this, PEARL's ``meta_batch`` (16)
            over which it sums the KL; None: the sum over slices.
        resample_every: while acting, steps between two draws of ``z`` from the posterior.
            None (the default): one draw per rollout, as PEARL; the recipes set it to the
            task's rollout length (:meth:`task_defaults`); without a task, one draw per
            episode (the prior's, at its first step).

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> agent = make_agent(2, 2, algo="pearl", latent_size=3, encoder_layers=(16,), num_cells=(16,))
        >>> type(agent.actor_encoder).__name__, len(agent.encoders), sorted(agent.parameter_groups())
        ('PEARLContextEncoder', 1, ['actor', 'alpha', 'critic', 'encoders'])
        >>> PEARL.task_defaults({"resample_every": None}, {"rollout_len": 60})
        {'resample_every': 60}
        >>> PEARL(kl_lambda=-1)
        Traceback (most recent call last):
        ...
        ValueError: kl_lambda must be >= 0 (a loss weight), got kl_lambda=-1
        >>> PEARL(context_from="episode")
        Traceback (most recent call last):
        ...
        ValueError: context_from must be one of ('task', 'slice'), got context_from='episode'
    """

    #: One encoder for actor and critic: PEARL's context encoder.
    single_encoder: ClassVar[bool] = True
    head_shortcut: ClassVar[bool] = False  # its paper's heads (raw inputs)

    def __init__(
        self,
        *,
        alpha_init: float = 0.2,
        context_from: str = "task",
        context_window: int = 400,
        latent_size: int = 5,
        encoder_layers: Sequence[int] = (200, 200, 200),
        next_obs_in_context: bool = True,
        kl_lambda: float = 0.1,
        context_transitions: int | None = 64,
        meta_batch: int | None = 16,
        resample_every: int | None = None,
        reward_scale: float = 5.0,
        fixed_alpha: bool = False,
    ):
        super().__init__(alpha_init=alpha_init, fixed_alpha=fixed_alpha)
        number = isinstance(reward_scale, int | float) and not isinstance(reward_scale, bool)
        if not (number and reward_scale > 0):
            raise ValueError(f"reward_scale must be a number > 0, got reward_scale={reward_scale!r}")
        self.reward_scale = float(reward_scale)
        if context_from not in CONTEXT_SOURCES:
            raise ValueError(f"context_from must be one of {CONTEXT_SOURCES}, got context_from={context_from!r}")
        for name, value in (
            ("latent_size", latent_size), ("resample_every", resample_every), ("context_window", context_window)
        ):
            if name == "resample_every" and value is None:
                continue
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {name}={value!r}")
        layers = tuple(encoder_layers)
        if not all(isinstance(n, int) and n >= 1 for n in layers):
            raise ValueError(
                f"encoder_layers must be a sequence of layer sizes >= 1, got encoder_layers={list(layers)}"
            )
        if not kl_lambda >= 0:
            raise ValueError(f"kl_lambda must be >= 0 (a loss weight), got kl_lambda={kl_lambda}")
        self.context_from = context_from
        self.context_window = context_window
        self.latent_size = latent_size
        self.encoder_layers = layers
        self.next_obs_in_context = bool(next_obs_in_context)
        self.kl_lambda = float(kl_lambda)
        self.context_transitions = check_context_transitions(context_transitions)
        self.meta_batch = check_context_transitions(meta_batch, "meta_batch", "the KL summed over slices")
        self.resample_every = resample_every

    @classmethod
    def task_defaults(cls, options, task) -> dict:
        """``resample_every=None`` becomes the task's ``rollout_len``: one ``z`` per rollout.

        Warns when ``z`` would never be drawn from a posterior while acting (``resample_every``
        at least the episode's length, as on Wind, whose episode is one rollout): every
        episode then acts on a prior draw, so the context cannot help the policy.

        Examples:
            >>> import warnings
            >>> with warnings.catch_warnings(record=True) as caught:
            ...     warnings.simplefilter("always")
            ...     PEARL.task_defaults({"resample_every": None}, {"name": "Wind", "rollout_len": 75, "max_steps": 75})
            {'resample_every': 75}
            >>> "acts on a prior draw of z" in str(caught[0].message)
            True
        """
        options = dict(options)
        if options.get("resample_every", None) is None and task.get("rollout_len") is not None:
            options["resample_every"] = task["rollout_len"]
        every, steps = options.get("resample_every"), task.get("max_steps")
        if every is not None and steps is not None and every >= steps:
            warnings.warn(
                f"algo=pearl on {task.get('name', 'this task')!r}: resample_every={every} >= the episode's "
                f"{steps} steps, so every episode acts on a prior draw of z (no posterior while acting); "
                f"set algo.resample_every below {steps} to infer z within the episode",
                stacklevel=2,
            )
        return options

    def make_encoder(
        self, observation_size: int, action_size: int, *, name: str = "actor", **encoder_options
    ) -> PEARLContextEncoder:
        """PEARL's context encoder (``make_agent`` calls this in place of building a
        ``ContextEncoder``; the recurrent encoders' ``encoder_options`` do not apply)."""
        return PEARLContextEncoder(
            observation_size, action_size, latent_size=self.latent_size, layers=self.encoder_layers,
            next_observation=self.next_obs_in_context, resample_every=self.resample_every, name=name,
        )  # fmt: skip

    def make_loss(
        self,
        actor_head: TensorDictModuleBase,
        critic_head: TensorDictModuleBase,
        actor_encoder: PEARLContextEncoder,
        critic_encoder: PEARLContextEncoder | None,
        *,
        action_spec: TensorSpec,
        **loss_options,
    ) -> PEARLLoss:
        """:class:`~torchrl_gruode.objectives.pearl.PEARLLoss` on the context encoder ``actor_encoder``.

        The context KL options of the recurrent losses (``kl_weight``, ``kl_prior``,
        ``kl_reduction``, ``target_encoders``) are dropped: PEARL's KL is ``kl_lambda``'s.

        Raises:
            ValueError: a separate ``critic_encoder`` (PEARL has one context encoder).
        """
        self.check_one_encoder(actor_encoder, critic_encoder, "keeps one context encoder that actor and critic read")
        for key in ("kl_weight", "kl_prior", "kl_reduction", "target_encoders"):
            loss_options.pop(key, None)
        return PEARLLoss(
            actor_head, critic_head, actor_encoder, kl_lambda=self.kl_lambda,
            context_transitions=self.context_transitions, meta_batch=self.meta_batch, action_spec=action_spec,
            alpha_init=self.alpha_init, fixed_alpha=self.fixed_alpha, reward_scale=self.reward_scale, **loss_options,
        )  # fmt: skip

    def bind_replay_buffer(self, loss: PEARLLoss, buffer, env=None) -> None:
        """With ``context_from="task"``, the loss draws each slice's context from ``buffer``
        (a :class:`~torchrl_gruode.training.task_context.TaskContextSampler` as its
        ``context_source``); with ``"slice"`` it reads the batch only.

        Raises:
            ValueError: ``context_from="task"`` and an ``env`` that writes no task index.

        Examples:
            >>> from torchrl_gruode.envs import make_env
            >>> from torchrl_gruode.training import make_replay_buffer
            >>> buffer = make_replay_buffer(size=100, num_slices=2, slice_len=4)
            >>> PEARL().bind_replay_buffer(None, buffer, make_env("Pendulum-V"))
            Traceback (most recent call last):
            ...
            ValueError: algo.context_from='task' draws a slice's context from its task's transitions, but the env writes no 'task_id' (the meta-RL tasks do: SemiCircle, Wind, HalfCheetahDir); use algo.context_from=slice
        """
        if self.context_from == "slice":
            return
        if env is not None and keys.TASK_ID not in env.observation_spec.keys():
            raise ValueError(
                f"algo.context_from='task' draws a slice's context from its task's transitions, but "
                f"the env writes no {keys.TASK_ID!r} (the meta-RL tasks do: SemiCircle, Wind, "
                "HalfCheetahDir); use algo.context_from=slice"
            )
        # here, not at the top: torchrl_gruode.training imports the schema, which needs this registry
        from torchrl_gruode.training.task_context import TaskContextSampler

        loss.context_source = TaskContextSampler(
            buffer, transitions=self.context_transitions, window=self.context_window
        )

    def make_exploration_policy(
        self,
        encoders: list,
        actor_head: TensorDictModuleBase,
        policy: TensorDictModuleBase,
        *,
        action_spec: TensorSpec,
        device="cpu",
    ) -> TensorDictModuleBase:
        """The evaluation policy itself (encoder step, then the tanh-Gaussian actor): it samples
        the action when exploring and ``z`` always (posterior sampling)."""
        return policy


def _default(option: str):
    """An option's default, where it is stated: ``PEARL.__init__``."""
    return inspect.signature(PEARL.__init__).parameters[option].default


def _agent(default=None, *, factory=None):
    """A config field that is also a ``make_agent`` argument."""
    if factory is not None:
        return field(default_factory=factory, metadata={"agent": True})
    return field(default=default, metadata={"agent": True})


# The recipes' schema of algo=pearl (conf/algo/pearl.yaml inherits base_pearl); the defaults are
# PEARL's above. Imported here so that the algorithm is one file (schema -> algorithms is the
# other direction of the import: the schema module only needs the registry, defined by now).
from torchrl_gruode.training.schema import SACConfig, register_algo_config  # noqa: E402


@dataclass
class PEARLConfig(SACConfig):
    """PEARL's options in the recipes (``algo=pearl``); defaults: :class:`PEARL`'s.

    Examples:
        >>> cfg = PEARLConfig()
        >>> cfg.name, cfg.latent_size, cfg.context_from, cfg.reward_scale, cfg.latent_size == PEARL().latent_size
        ('pearl', 5, 'task', 5.0, True)
    """

    name: str = field(default="pearl", metadata={"agent": "algo"})
    context_from: str = _agent(_default("context_from"))  # task | slice
    context_window: int = _agent(_default("context_window"))  # with context_from=task
    latent_size: int = _agent(_default("latent_size"))
    encoder_layers: List[int] = _agent(factory=lambda: _default("encoder_layers"))  # noqa: UP006
    next_obs_in_context: bool = _agent(_default("next_obs_in_context"))  # False: (o, a, r)
    kl_lambda: float = _agent(_default("kl_lambda"))
    context_transitions: Optional[int] = _agent(_default("context_transitions"))  # noqa: UP045 (None: all)
    meta_batch: Optional[int] = _agent(_default("meta_batch"))  # noqa: UP045 (the KL: mean x this; None: sum)
    resample_every: Optional[int] = _agent(_default("resample_every"))  # noqa: UP045 (acting: steps between draws of z; None: the rollout length)
    reward_scale: float = _agent(_default("reward_scale"))  # the critic's target reads reward_scale * r


register_algo_config(PEARLConfig)
