"""Agent builders: encoders, actor and critic heads, policies and the loss, from plain arguments.

:func:`make_agent` is what the recipes call (and what tests call directly). The
actor reads ``(observation, actor context)``, the critic ``(observation, action,
critic context)``, each through an MLP [256, 256]; each has its own
:class:`~torchrl_gruode.modules.ContextEncoder` unless ``shared_encoder=True``
(the paper's Table 7 ablation).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, TensorSpec
from torchrl.envs import Transform
from torchrl.modules import (
    MLP,
    AdditiveGaussianModule,
    ProbabilisticActor,
    TanhNormal,
    ValueOperator,
)

from torchrl_gruode.initialization import (
    ACTOR_LAST_BOUND,
    CRITIC_LAST_BOUND,
    check_init,
    init_mlp_,
    init_recurrent_,
)
from torchrl_gruode.modules.acting import ActingPolicy
from torchrl_gruode.modules.encoders import CORES, ContextEncoder
from torchrl_gruode.objectives import RecurrentSACLoss, RecurrentTD3Loss

__all__ = [
    "ALGOS", "Agent", "make_agent", "make_actor_head", "make_critic_head", "fed_inputs",
    "OutputLinear",
]  # fmt: skip

ALGOS = ("sac", "td3")


@dataclass
class Agent:
    """Everything a training recipe needs about the agent.

    Attributes:
        actor_encoder, critic_encoder: the context encoders (the same object when shared).
        actor_head, critic_head: the MLP heads.
        policy: encoder + actor head, for evaluation (deterministic under
            ``set_exploration_type(DETERMINISTIC)``).
        exploration_policy: the policy used for collection (SAC samples; TD3 adds
            Gaussian noise 0.1): an :class:`~torchrl_gruode.modules.acting.ActingPolicy`,
            the same math as ``policy`` without the TensorDict plumbing.
        loss: :class:`~torchrl_gruode.objectives.RecurrentSACLoss` or
            :class:`~torchrl_gruode.objectives.RecurrentTD3Loss`.
        algo: ``"sac"`` or ``"td3"``.
        primers: the env transforms that give the collection policy its states.

    Examples:
        >>> agent = make_agent(3, 1, algo="sac", encoder="gru", hidden_size=8)
        >>> agent.actor_encoder is not agent.critic_encoder, len(agent.encoders)
        (True, 2)
        >>> [type(p).__name__ for p in agent.primers]
        ['TensorDictPrimer']
    """

    actor_encoder: ContextEncoder
    critic_encoder: ContextEncoder
    actor_head: TensorDictModule
    critic_head: TensorDictModule
    policy: TensorDictSequential
    exploration_policy: TensorDictSequential
    loss: RecurrentSACLoss | RecurrentTD3Loss
    algo: str
    primers: list[Transform] = field(default_factory=list)

    @property
    def encoders(self) -> list[ContextEncoder]:
        """The distinct encoders (one when shared)."""
        if self.actor_encoder is self.critic_encoder:
            return [self.actor_encoder]
        return [self.actor_encoder, self.critic_encoder]

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """Trainable parameters by role: ``actor``, ``critic``, ``encoders``, ``alpha``.

        Examples:
            >>> agent = make_agent(3, 1, hidden_size=8)
            >>> sorted(agent.parameter_groups())
            ['actor', 'alpha', 'critic', 'encoders']
        """
        groups = {
            "actor": list(self.loss.actor_network_params.values(True, True)),
            "critic": list(self.loss.qvalue_network_params.values(True, True)),
            "encoders": [p for enc in self.encoders for p in enc.parameters()],
        }
        groups["alpha"] = [self.loss.log_alpha] if self.algo == "sac" else []
        return groups


class OutputLinear(nn.Linear):
    """An ``nn.Linear`` that computes in its weights' dtype (fp32) under ``torch.autocast``.

    The heads' output layers: Q-values and the policy's parameters (and so the
    targets, log-probabilities and losses computed from them) stay in fp32 when the
    update runs its matrix products in bf16 (``Updater(precision="bf16")``); the
    layer is one row of the head's FLOPs. Outside autocast it is a plain ``Linear``
    (same parameters, same state dict).

    Examples:
        >>> import torch
        >>> layer = OutputLinear(4, 1)
        >>> with torch.autocast("cpu", dtype=torch.bfloat16):
        ...     layer(torch.randn(2, 4, dtype=torch.bfloat16)).dtype
        torch.float32
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        device = x.device.type
        if device in ("cpu", "cuda") and torch.is_autocast_enabled(device):
            with torch.autocast(device, enabled=False):
                return nn.functional.linear(x.to(self.weight.dtype), self.weight, self.bias)
        return super().forward(x)


def _fp32_output(mlp: nn.Sequential) -> nn.Sequential:
    """Make the last ``Linear`` of a TorchRL ``MLP`` an :class:`OutputLinear` (in place)."""
    last = mlp[-1]
    if type(last) is not nn.Linear:
        raise TypeError(f"expected the MLP to end in an nn.Linear, got {type(last).__name__}")
    last.__class__ = OutputLinear
    return mlp


class _Head(nn.Module):
    """An MLP over the concatenated inputs, then an output map (TorchRL's MLP concatenates)."""

    def __init__(self, in_features: int, out_features: int, num_cells, out_map: nn.Module):
        super().__init__()
        # ReLU hidden layers, as the networks of the code the paper builds on
        self.mlp = MLP(
            in_features=in_features, out_features=out_features, num_cells=list(num_cells),
            activation_class=nn.ReLU,
        )  # fmt: skip
        _fp32_output(self.mlp)
        self.out_map = out_map

    def forward(self, *inputs):
        return self.out_map(self.mlp(*inputs))


def _bounded(action_spec: TensorSpec | None, action_size: int) -> Bounded:
    if action_spec is None:
        return Bounded(-1.0, 1.0, shape=(action_size,))
    return action_spec


def make_actor_head(
    observation_size: int,
    action_size: int,
    context_size: int,
    *,
    algo: Literal["sac", "td3"],
    action_spec: TensorSpec | None = None,
    num_cells: tuple[int, ...] = (256, 256),
    observation_key: str = "observation",
    context_key: str = "actor_context",
) -> TensorDictModule:
    """The actor MLP on ``(observation, context)``: tanh-Gaussian (SAC) or tanh (TD3).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> head = make_actor_head(3, 2, 8, algo="td3")
        >>> td = TensorDict({"observation": torch.zeros(3), "actor_context": torch.zeros(8)}, [])
        >>> head(td)["action"].shape
        torch.Size([2])
    """
    spec = _bounded(action_spec, action_size)
    in_features = observation_size + context_size
    if algo == "sac":
        net = _Head(in_features, 2 * action_size, num_cells, NormalParamExtractor())
        module = TensorDictModule(net, in_keys=[observation_key, context_key], out_keys=["loc", "scale"])
        return ProbabilisticActor(
            module,
            in_keys=["loc", "scale"],
            spec=spec,
            distribution_class=TanhNormal,
            distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
            return_log_prob=False,
        )
    if algo == "td3":
        net = _Head(in_features, action_size, num_cells, nn.Tanh())
        return TensorDictModule(net, in_keys=[observation_key, context_key], out_keys=["action"])
    raise ValueError(f"unknown algo={algo!r}; choose one of {ALGOS}")


def make_critic_head(
    observation_size: int,
    action_size: int,
    context_size: int,
    *,
    num_cells: tuple[int, ...] = (256, 256),
    observation_key: str = "observation",
    context_key: str = "critic_context",
) -> ValueOperator:
    """The Q MLP on ``(observation, action, context)``, writing ``"state_action_value"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> q = make_critic_head(3, 2, 8)
        >>> td = TensorDict({"observation": torch.zeros(5, 3), "action": torch.zeros(5, 2),
        ...                  "critic_context": torch.zeros(5, 8)}, [5])
        >>> q(td)["state_action_value"].shape
        torch.Size([5, 1])
    """
    net = MLP(
        in_features=observation_size + action_size + context_size,
        out_features=1,
        num_cells=list(num_cells),
        activation_class=nn.ReLU,
    )
    return ValueOperator(_fp32_output(net), in_keys=[observation_key, "action", context_key])


def fed_inputs(
    inputs: str, *, observation_embedding: int, action_embedding: int, reward_embedding: int
) -> str:
    """The encoder inputs actually fed: an embedding size of 0 drops that input.

    As in the code the paper runs (an embedder of size 0 returns an empty
    tensor), ``action_embedding=0`` removes ``"a"`` (the previous action) and
    ``reward_embedding=0`` removes ``"r"`` (the previous reward) from ``inputs``;
    the encoder then neither embeds nor reads that key. The observation is always
    fed: its embedding must be >= 1.

    Examples:
        >>> fed_inputs("oar", observation_embedding=32, action_embedding=0, reward_embedding=8)
        'or'
        >>> fed_inputs("oard", observation_embedding=32, action_embedding=8, reward_embedding=0)
        'oad'
        >>> fed_inputs("oar", observation_embedding=0, action_embedding=8, reward_embedding=8)
        Traceback (most recent call last):
        ...
        ValueError: observation_embedding must be >= 1 (the observation is always fed), got observation_embedding=0
    """
    if observation_embedding < 1:
        raise ValueError(
            "observation_embedding must be >= 1 (the observation is always fed), "
            f"got observation_embedding={observation_embedding}"
        )
    for key, value in (("action_embedding", action_embedding), ("reward_embedding", reward_embedding)):
        if value < 0:
            raise ValueError(f"{key} must be >= 0 (0: that input is not fed), got {key}={value}")
    drop = ("a" if action_embedding == 0 else "") + ("r" if reward_embedding == 0 else "")
    return "".join(c for c in inputs if c not in drop)


def make_agent(
    observation_size: int,
    action_size: int,
    *,
    algo: Literal["sac", "td3"] = "sac",
    encoder: str = "gruode",
    shared_encoder: bool = False,
    inputs: str = "oar",
    hidden_size: int = 128,
    context_size: int = 64,
    features: Literal["params", "mean", "sample"] = "params",
    method: str = "euler",
    steps: int = 1,
    dt: float = 0.1,
    dt_key: str | None = None,
    initial_state: Literal["zero", "stored"] = "zero",
    burn_in: int = 0,
    observation_embedding: int = 32,
    action_embedding: int = 16,
    reward_embedding: int = 16,
    num_cells: tuple[int, ...] = (256, 256),
    gamma: float = 0.99,
    kl_weight: float = 0.5,
    kl_prior: str = "previous",
    kl_reduction: str = "sum",
    target_encoders: bool = True,
    alpha_init: float = 0.2,
    exploration_noise: float = 0.1,
    policy_noise: float = 0.2,
    noise_clip: float = 0.5,
    action_spec: TensorSpec | None = None,
    init: str = "torch",
    device: torch.device | str = "cpu",
) -> Agent:
    """Build encoders, heads, policies and the loss of one agent.

    Args:
        observation_size: features of the (partial) observation.
        action_size: features of the action (actions live in [-1, 1]).

    Keyword Args:
        algo: ``"sac"`` or ``"td3"``.
        encoder: the core, one of ``gruode``, ``gru``, ``lstm``, ``mlp``.
        shared_encoder: one encoder for actor and critic (ablation).
        inputs: what the encoders read (``"oar"``: observation, previous action,
            previous reward; see :func:`~torchrl_gruode.modules.encoders.check_inputs`).
        hidden_size, context_size, features: encoder sizes and how the context is read.
        method, steps, dt, dt_key: the GRU-ODE solver and interval (``dt_key="dt"``
            reads the env's interval per step).
        initial_state, burn_in: the encoder state at a slice start.
        observation_embedding, action_embedding, reward_embedding: embedding sizes;
            0 for the action or the reward drops that input (see :func:`fed_inputs`).
        num_cells: hidden layers of actor and critic MLPs.
        gamma, kl_weight, kl_prior, kl_reduction, target_encoders: loss options.
        alpha_init: SAC's initial entropy coefficient.
        exploration_noise, policy_noise, noise_clip: TD3's noises.
        action_spec: the env's action spec (default: a box [-1, 1]^action_size).
        init: the networks' initialisation, ``"torch"`` (PyTorch's own) or
            ``"pomdp_baselines"`` (small last layers, orthogonal recurrent cells; see
            :mod:`torchrl_gruode.initialization`).
        device: where the modules live.

    Examples:
        >>> agent = make_agent(3, 1, algo="td3", encoder="lstm", hidden_size=16)
        >>> [enc.core_name for enc in agent.encoders]
        ['lstm', 'lstm']
        >>> make_agent(3, 1, encoder="transformer")
        Traceback (most recent call last):
        ...
        ValueError: unknown encoder='transformer'; choose one of ('gruode', 'gru', 'lstm', 'mlp')
        >>> agent = make_agent(2, 2, action_embedding=0, reward_embedding=8, hidden_size=8)
        >>> "prev_action" in agent.actor_encoder.in_keys, agent.actor_encoder.embed.out_features
        (False, 40)
    """
    if algo not in ALGOS:
        raise ValueError(f"unknown algo={algo!r}; choose one of {ALGOS}")
    check_init(init)
    if encoder not in CORES:
        raise ValueError(f"unknown encoder={encoder!r}; choose one of {CORES}")
    spec = _bounded(action_spec, action_size)
    inputs = fed_inputs(
        inputs, observation_embedding=observation_embedding,
        action_embedding=action_embedding, reward_embedding=reward_embedding,
    )  # fmt: skip
    enc_kwargs = dict(
        core=encoder, inputs=inputs, hidden_size=hidden_size, context_size=context_size,
        features=features, method=method, steps=steps, dt=dt, dt_key=dt_key,
        initial_state=initial_state, observation_embedding=observation_embedding,
        action_embedding=action_embedding, reward_embedding=reward_embedding,
    )  # fmt: skip
    actor_encoder = ContextEncoder(observation_size, action_size, name="actor", **enc_kwargs)
    critic_encoder = (
        actor_encoder
        if shared_encoder
        else ContextEncoder(observation_size, action_size, name="critic", **enc_kwargs)
    )
    actor_head = make_actor_head(
        observation_size, action_size, actor_encoder.out_features,
        algo=algo, action_spec=spec, num_cells=num_cells, context_key=actor_encoder.context_key,
    )  # fmt: skip
    critic_head = make_critic_head(
        observation_size, action_size, critic_encoder.out_features,
        num_cells=num_cells, context_key="critic_context",
    )  # fmt: skip
    if check_init(init) == "pomdp_baselines":  # before the loss copies targets and critics
        init_mlp_(actor_head, last_bound=ACTOR_LAST_BOUND)
        init_mlp_(critic_head, last_bound=CRITIC_LAST_BOUND)
        for enc in {id(e): e for e in (actor_encoder, critic_encoder)}.values():
            init_recurrent_(enc)
    # Collection runs the actor encoder; with initial_state="stored" the critic
    # encoder runs too, so that its state is recorded for the training slices.
    collect_encoders = [actor_encoder]
    if initial_state == "stored" and not shared_encoder:
        collect_encoders.append(critic_encoder)
    policy = TensorDictSequential(*collect_encoders, actor_head)
    loss_kwargs = dict(
        action_spec=spec, gamma=gamma, kl_weight=kl_weight, kl_prior=kl_prior,
        kl_reduction=kl_reduction, target_encoders=target_encoders, burn_in=burn_in,
    )  # fmt: skip
    critic_for_loss = None if shared_encoder else critic_encoder
    if algo == "sac":
        loss = RecurrentSACLoss(
            actor_head, critic_head, actor_encoder, critic_for_loss, alpha_init=alpha_init, **loss_kwargs
        )
        exploration_policy = ActingPolicy(
            collect_encoders, actor_head.module[0].module, policy, kind="tanh_normal"
        )
    else:
        loss = RecurrentTD3Loss(
            actor_head, critic_head, actor_encoder, critic_for_loss,
            policy_noise=policy_noise, noise_clip=noise_clip, **loss_kwargs,
        )  # fmt: skip
        noise = AdditiveGaussianModule(
            spec=spec, sigma_init=exploration_noise, sigma_end=exploration_noise,
            annealing_num_steps=1, device=device,
        )  # fmt: skip
        exploration_policy = ActingPolicy(
            collect_encoders, actor_head.module, TensorDictSequential(policy, noise),
            kind="deterministic", noise=noise,
        )  # fmt: skip
    primers = [p for p in (enc.make_tensordict_primer() for enc in collect_encoders) if p is not None]
    agent = Agent(
        actor_encoder=actor_encoder,
        critic_encoder=critic_encoder,
        actor_head=actor_head,
        critic_head=critic_head,
        policy=policy,
        exploration_policy=exploration_policy,
        loss=loss,
        algo=algo,
        primers=primers,
    )
    loss.to(device)
    return agent
