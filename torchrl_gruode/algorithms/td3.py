"""TD3: a deterministic tanh actor with Gaussian exploration, twin Q heads, target smoothing."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import AdditiveGaussianModule

from torchrl_gruode import keys
from torchrl_gruode.algorithms.base import Algorithm, register_algorithm
from torchrl_gruode.algorithms.heads import MLPHead
from torchrl_gruode.modules.acting import ActingPolicy
from torchrl_gruode.modules.encoders import ContextEncoder
from torchrl_gruode.objectives import RecurrentTD3Loss
from torchrl_gruode.objectives.recurrent import ACTOR_CONTEXT
from torchrl_gruode.objectives.td3 import ACTOR_Q

__all__ = ["TD3"]


@register_algorithm("td3")
class TD3(Algorithm):
    """TD3 on the recurrent loss :class:`~torchrl_gruode.objectives.RecurrentTD3Loss`.

    The actor head is an MLP with a tanh output; collection adds the noise of
    :meth:`make_exploration_noise` (Gaussian, ``exploration_noise``) when exploring.
    The loss keeps target actor, critics (and encoders): a ``SoftUpdate`` moves
    them, with the delayed actor (``Updater(policy_delay=2)``). Parameter groups:
    ``actor``, ``critic``, ``encoders`` and an empty ``alpha`` (so that SAC and TD3
    runs log the same gradient-norm columns).

    Keyword Args:
        exploration_noise: standard deviation of the collection noise (>= 0).
        policy_noise: standard deviation of the target policy smoothing noise (>= 0).
        noise_clip: its clipping bound (>= 0).
        actor_q: what the actor maximises: ``"first"``, Q1 (Fujimoto et al., TorchRL's
            ``TD3Loss``), or ``"min"``, min(Q1, Q2) (pomdp-baselines' recurrent TD3).

    Subclasses change the exploration by overriding :meth:`make_exploration_noise`.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> agent = make_agent(3, 1, algo="td3", encoder="gru", hidden_size=8, exploration_noise=0.3)
        >>> agent.algorithm, round(float(agent.exploration_policy.noise.sigma), 6)
        (TD3(exploration_noise=0.3, policy_noise=0.2, noise_clip=0.5, actor_q='first'), 0.3)
        >>> TD3(noise_clip=-1)
        Traceback (most recent call last):
        ...
        ValueError: noise_clip must be >= 0, got noise_clip=-1
    """

    head_shortcut: ClassVar[bool] = True  # the authors' heads (make_agent(head_shortcut=True))

    def __init__(
        self,
        *,
        exploration_noise: float = 0.1,
        policy_noise: float = 0.2,
        noise_clip: float = 0.5,
        actor_q: str = "first",
    ):
        for key, value in (
            ("exploration_noise", exploration_noise), ("policy_noise", policy_noise), ("noise_clip", noise_clip),
        ):  # fmt: skip
            if not value >= 0:
                raise ValueError(f"{key} must be >= 0, got {key}={value}")
        self.exploration_noise = float(exploration_noise)
        self.policy_noise = float(policy_noise)
        self.noise_clip = float(noise_clip)
        if actor_q not in ACTOR_Q:
            raise ValueError(f"actor_q must be one of {ACTOR_Q}, got actor_q={actor_q!r}")
        self.actor_q = actor_q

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
        shortcut: int = 0,
    ) -> TensorDictModule:
        """MLP -> tanh, writing ``"action"`` in ``[-1, 1]``."""
        net = MLPHead(
            observation_size + context_size, action_size, num_cells, nn.Tanh(),
            shortcut=shortcut, context_features=context_size,
        )  # fmt: skip
        return TensorDictModule(net, in_keys=[observation_key, context_key], out_keys=[keys.ACTION])

    def make_loss(
        self,
        actor_head: TensorDictModuleBase,
        critic_head: TensorDictModuleBase,
        actor_encoder: ContextEncoder,
        critic_encoder: ContextEncoder | None,
        *,
        action_spec: TensorSpec,
        **loss_options,
    ) -> RecurrentTD3Loss:
        """:class:`~torchrl_gruode.objectives.RecurrentTD3Loss` with this algorithm's target noise."""
        return RecurrentTD3Loss(
            actor_head, critic_head, actor_encoder, critic_encoder, action_spec=action_spec,
            policy_noise=self.policy_noise, noise_clip=self.noise_clip, actor_q=self.actor_q,
            **loss_options,
        )  # fmt: skip

    def make_exploration_noise(self, action_spec: TensorSpec, device="cpu") -> TensorDictModuleBase:
        """The module that perturbs ``"action"`` when exploring (TorchRL's additive Gaussian).

        Like TorchRL's exploration modules, it acts only when the exploration type is
        random, and keeps the action inside ``action_spec``.
        """
        return AdditiveGaussianModule(
            spec=action_spec, sigma_init=self.exploration_noise, sigma_end=self.exploration_noise,
            annealing_num_steps=1, device=device,
        )  # fmt: skip

    def make_exploration_policy(
        self,
        encoders: list[ContextEncoder],
        actor_head: TensorDictModuleBase,
        policy: TensorDictModuleBase,
        *,
        action_spec: TensorSpec,
        device="cpu",
    ) -> ActingPolicy:
        """The deterministic action, then :meth:`make_exploration_noise`'s module."""
        noise = self.make_exploration_noise(action_spec, device)
        return ActingPolicy(
            encoders, actor_head.module, TensorDictSequential(policy, noise),
            kind="deterministic", noise=noise,
        )  # fmt: skip

    def parameter_groups(self, loss, encoders) -> dict[str, list[nn.Parameter]]:
        """``actor``, ``critic``, ``encoders``, and ``alpha`` empty (TD3 has no entropy term)."""
        groups = super().parameter_groups(loss, encoders)
        groups["alpha"] = []
        return groups
