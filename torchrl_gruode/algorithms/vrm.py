"""VRM, variational recurrent models (Han, Doya & Tani 2019): SAC on two models' recurrent states.

Two variational RNNs of the observation-reward-action sequence
(:class:`~torchrl_gruode.modules.vrm_model.VRMEncoder`: latents ``z_t`` with learned
priors and posteriors, an LSTM state ``d_t``, a Gaussian decoder of ``(o_t, r_t)``), each
trained by its ELBO only; SAC's actor and critic read the observation and the two
models' states ``concat(d^fim_t, d^klm_t)``, detached
(:class:`~torchrl_gruode.objectives.vrm.VRMLoss`). VRM's controller reads ``x_t = (o_t, r_t)``
next to the states; the heads here read ``o_t``, as every head of the library (``r_t`` is in
both states).

**The pre-training phase in this library's loop.** VRM collects random-action steps,
trains the *first-impression* model on them (5000 updates at once) and then freezes it,
while the *keep-learning* model and SAC train from then on. Here an update is one
loss: the first ``pretrain_updates`` updates (they start once ``frames.init_random``
frames are collected) train the first-impression model only; from update
``pretrain_updates + 1`` on, its parameters receive no gradient (so Adam leaves them
unchanged) and each update trains the keep-learning model and SAC together. The recipe's
loop keeps collecting meanwhile, with the actor as initialised (``frames.init_updates=true``
makes the first update phase hold the random frames' updates, nearer VRM's one block).

**dt** (irregular tasks): with ``experiment=irregular`` (``encoder.use_env_dt=true``) both
models read the step's interval as an extra input of the recurrence (the prior and the
posterior of ``z_t`` and the cell's step to ``d_t``), so the buffer stores it.

The recipes' ``encoder.*`` sizes, cores and embeddings and the context KL (``loss.kl_*``)
do not apply: the models have their own options (``algo.rnn_size``, ``algo.latent_size``,
...); ``encoder.use_env_dt`` and ``encoder.burn_in`` (steps that only warm the models'
states) do. The recipes' options are :class:`VRMConfig` (``conf/algo/vrm.yaml``),
registered here with :func:`~torchrl_gruode.training.schema.register_algo_config`.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, List, Optional  # noqa: UP035 (OmegaConf reads List at runtime)

from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import TensorSpec

from torchrl_gruode.algorithms.base import register_algorithm
from torchrl_gruode.algorithms.sac import SAC
from torchrl_gruode.modules.vrm_model import CELLS, DECODE_FROM, VRMEncoder
from torchrl_gruode.objectives.vrm import VRMLoss
from torchrl_gruode.training.schema import SACConfig, register_algo_config

__all__ = ["VRM", "VRMConfig"]


def _int_at_least(value, low: int, name: str) -> int:
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
        raise ValueError(f"{name} must be an int >= {low}, got {name}={value!r}")
    return value


def _number(value, name: str, *, positive: bool) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or not (value > 0 if positive else value >= 0):
        raise ValueError(f"{name} must be a finite number {'>' if positive else '>='} 0, got {name}={value!r}")
    return float(value)


def _layers(layers, name: str, *, allow_empty: bool) -> tuple[int, ...]:
    layers = tuple(layers)
    if (not layers and not allow_empty) or not all(
        isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in layers
    ):
        what = "a non-empty sequence" if not allow_empty else "a sequence"
        raise ValueError(f"{name} must be {what} of layer sizes >= 1, got {name}={list(layers)}")
    return layers


@register_algorithm("vrm")
class VRM(SAC):
    """VRM: SAC on ``(observation, d^fim, d^klm)``, the two models trained by their ELBOs.

    The agent's one encoder (:attr:`single_encoder`) is the
    :class:`~torchrl_gruode.modules.vrm_model.VRMEncoder` of both models, built by
    :meth:`make_encoder` in place of a ``ContextEncoder``. Parameter groups: SAC's
    (``actor``, ``critic``, ``alpha``; ``encoders`` is empty) and ``model``, both models, at
    ``model_lr`` (:meth:`learning_rates`). Defaults are VRM's (its ``run_experiment.py``:
    LSTM 256, ``z`` 64, feature / prior / posterior layers [128], decoder [128, 128],
    model learning rate 8e-4, 5000 pre-training updates).

    Keyword Args:
        alpha_init: SAC's initial entropy coefficient (VRM's ``beta_h="auto_1.0"``: 1.0, tuned).
        latent_size: dimensions of each model's ``z``.
        rnn_size: units of each model's recurrent cell (the heads read ``2 * rnn_size``).
        cell: ``"lstm"`` (VRM) or ``"gru"``.
        model_layers: hidden sizes of the models' feature net, prior and posterior (not empty).
        decoder_layers: hidden sizes of the models' decoder.
        model_lr: the models' learning rate (the optimiser's ``model`` group).
        model_kl_weight: the weight of the ELBO's KL term, which the loss sums over ``z``'s
            dimensions, as the log-likelihood over ``x``'s. None (the default): VRM's code's
            balance, ``(observation_size + 1) / latent_size`` (its ``vrdm.py`` averages the
            KL over ``z``'s dimensions and the log-likelihood over ``x = (o, r)``'s, which
            weighs the summed KL by that ratio: 2 / 64 on Pendulum-V); 1: the ELBO as the
            paper writes it.
        pretrain_updates: the first updates train the first-impression model only (see the
            module's docstring); 0 freezes it at its initialisation.
        decode_from: ``"posterior"`` (the paper's ELBO) or ``"prior"`` (VRM's public code,
            a one-step prediction): the sample of ``z_t`` the decoder reads.
        cell_reads_action: the models' cells read ``a_{t-1}`` (False: VRM's code, whose cell
            reads ``[phi(x_t), z_t]``).

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> agent = make_agent(3, 1, algo="vrm", latent_size=2, rnn_size=4, model_layers=(8,),
        ...                    decoder_layers=(8,), num_cells=(8,), model_lr=1e-3)
        >>> type(agent.actor_encoder).__name__, len(agent.encoders), agent.algorithm.learning_rates()
        ('VRMEncoder', 1, {'model': 0.001})
        >>> sorted(k for k, v in agent.parameter_groups().items() if v)
        ['actor', 'alpha', 'critic', 'model']
        >>> agent.loss.model_kl_weight == (3 + 1) / 2  # VRM's code: (observation_size + 1) / latent_size
        True
        >>> VRM(rnn_size=0)
        Traceback (most recent call last):
        ...
        ValueError: rnn_size must be an int >= 1, got rnn_size=0
    """

    #: One encoder for actor and critic: the two models.
    single_encoder: ClassVar[bool] = True
    head_shortcut: ClassVar[bool] = False  # its paper's heads (raw inputs)

    def __init__(
        self,
        *,
        alpha_init: float = 1.0,
        latent_size: int = 64,
        rnn_size: int = 256,
        cell: str = "lstm",
        model_layers: Sequence[int] = (128,),
        decoder_layers: Sequence[int] = (128, 128),
        model_lr: float = 8e-4,
        model_kl_weight: float | None = None,
        pretrain_updates: int = 5000,
        decode_from: str = "posterior",
        cell_reads_action: bool = True,
    ):
        super().__init__(alpha_init=alpha_init)
        self.latent_size = _int_at_least(latent_size, 1, "latent_size")
        self.rnn_size = _int_at_least(rnn_size, 1, "rnn_size")
        if cell not in CELLS:
            raise ValueError(f"cell={cell!r} is not a recurrent cell of VRM's model; choose one of {CELLS}")
        self.cell = cell
        self.model_layers = _layers(model_layers, "model_layers", allow_empty=False)
        self.decoder_layers = _layers(decoder_layers, "decoder_layers", allow_empty=True)
        self.model_lr = _number(model_lr, "model_lr", positive=True)
        self.model_kl_weight = (
            None if model_kl_weight is None else _number(model_kl_weight, "model_kl_weight", positive=False)
        )
        self.pretrain_updates = _int_at_least(pretrain_updates, 0, "pretrain_updates")
        if decode_from not in DECODE_FROM:
            raise ValueError(f"decode_from={decode_from!r} is not supported; expected one of {DECODE_FROM}")
        self.decode_from = decode_from
        self.cell_reads_action = bool(cell_reads_action)

    def make_encoder(
        self, observation_size: int, action_size: int, *, name: str = "actor", dt_key=None, **encoder_options
    ) -> VRMEncoder:
        """The two models (``make_agent`` calls this in place of building a ``ContextEncoder``;
        of the recurrent encoders' options only ``dt_key`` applies: the models read ``dt``
        when it is set)."""
        return VRMEncoder(
            observation_size, action_size, latent_size=self.latent_size, rnn_size=self.rnn_size,
            cell=self.cell, layers=self.model_layers, decoder_layers=self.decoder_layers,
            decode_from=self.decode_from, cell_reads_action=self.cell_reads_action, dt_key=dt_key, name=name,
        )  # fmt: skip

    def make_loss(
        self,
        actor_head: TensorDictModuleBase,
        critic_head: TensorDictModuleBase,
        actor_encoder: VRMEncoder,
        critic_encoder: VRMEncoder | None,
        *,
        action_spec: TensorSpec,
        **loss_options,
    ) -> VRMLoss:
        """:class:`~torchrl_gruode.objectives.vrm.VRMLoss` on the models ``actor_encoder``.

        The context-KL options (``kl_weight``, ``kl_prior``, ``kl_reduction``) and
        ``target_encoders`` are dropped: the models' KL is the ELBO's, and they have no targets.

        Raises:
            ValueError: a separate ``critic_encoder`` (actor and critic read the same models).
        """
        self.check_one_encoder(actor_encoder, critic_encoder, "keeps one pair of models that actor and critic read")
        for key in ("kl_weight", "kl_prior", "kl_reduction", "target_encoders"):
            loss_options.pop(key, None)
        kl_weight = self.model_kl_weight
        if kl_weight is None:  # VRM's code: KL averaged over z's dimensions, likelihood over x's
            kl_weight = (actor_encoder.observation_size + 1) / self.latent_size
        return VRMLoss(
            actor_head, critic_head, actor_encoder, model_kl_weight=kl_weight,
            pretrain_updates=self.pretrain_updates, action_spec=action_spec,
            alpha_init=self.alpha_init, **loss_options,
        )  # fmt: skip

    def make_exploration_policy(
        self,
        encoders: list,
        actor_head: TensorDictModuleBase,
        policy: TensorDictModuleBase,
        *,
        action_spec: TensorSpec,
        device="cpu",
    ) -> TensorDictModuleBase:
        """The evaluation policy itself (both models' step, then the tanh-Gaussian actor), which
        samples the action when exploring."""
        return policy

    def parameter_groups(self, loss, encoders) -> dict[str, list[nn.Parameter]]:
        """SAC's groups, ``encoders`` empty, and ``model``: both models."""
        groups = super().parameter_groups(loss, encoders)
        groups["encoders"] = []
        groups["model"] = loss.model_parameters()
        return groups

    def learning_rates(self) -> dict[str, float]:
        """The learning rates of this algorithm's own groups: ``{"model": model_lr}``."""
        return {"model": self.model_lr}


def _option(name: str, *, algo: bool = False) -> Any:
    """A config field that is a ``make_agent`` argument (the schema's ``agent`` metadata), whose
    default is :class:`VRM`'s (stated once, in its ``__init__``)."""
    if algo:
        return field(default="vrm", metadata={"agent": "algo"})
    default = inspect.signature(VRM.__init__).parameters[name].default
    if isinstance(default, tuple):
        return field(default_factory=lambda: default, metadata={"agent": True})
    return field(default=default, metadata={"agent": True})


@dataclass
class VRMConfig(SACConfig):
    """VRM's options in the recipes (``algo=vrm``, ``conf/algo/vrm.yaml``); defaults: :class:`VRM`'s.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.structured(VRMConfig)
        >>> cfg.name, cfg.rnn_size, cfg.model_layers, cfg.pretrain_updates
        ('vrm', 256, [128], 5000)
    """

    name: str = _option("name", algo=True)
    alpha_init: float = _option("alpha_init")
    latent_size: int = _option("latent_size")
    rnn_size: int = _option("rnn_size")
    cell: str = _option("cell")
    model_layers: List[int] = _option("model_layers")  # noqa: UP006
    decoder_layers: List[int] = _option("decoder_layers")  # noqa: UP006
    model_lr: float = _option("model_lr")
    model_kl_weight: Optional[float] = _option("model_kl_weight")  # noqa: UP045 (null: VRM's code's balance)
    pretrain_updates: int = _option("pretrain_updates")
    decode_from: str = _option("decode_from")  # posterior (the paper's ELBO) | prior (VRM's code)
    cell_reads_action: bool = _option("cell_reads_action")  # false: VRM's code's cell [phi(x), z]


register_algo_config(VRMConfig)
