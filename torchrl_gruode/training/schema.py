"""The structured config of ``recipes/train.py``: one dataclass per config group, in Hydra's ConfigStore.

Every default of ``conf/train.yaml`` and its groups is stated here, once. The
YAML files name what differs (an encoder's core, a task family's sizes, an
experiment's cadence) and inherit these through their defaults lists
(Hydra's "schema as defaults" pattern):

* ``conf/train.yaml`` starts with ``- base_train`` (:class:`TrainConfig`);
* each ``conf/encoder/*.yaml`` starts with ``- base_encoder`` (:class:`EncoderConfig`);
* each ``conf/algo/*.yaml`` with ``- base_<name>`` (:data:`ALGO_CONFIGS`; the
  algorithm options' defaults are read from the algorithm classes, where they are stated);
* each ``conf/logger/*.yaml`` with ``- base_<backend>`` (:data:`LOGGER_CONFIGS`).

Since the composed config is typed, a misspelt key (``optim.lrr=1``) or a value
of the wrong type (``optim.lr=abc``, ``frames.total=1.5``) is an error naming
the key when Hydra composes it, before any code runs; ranges are checked next
by :mod:`torchrl_gruode.training.validate`.

A field whose metadata holds ``agent`` is an argument of
:func:`~torchrl_gruode.agents.make_agent` (under its own name, or the name
``agent`` gives): :func:`~torchrl_gruode.training.config.agent_kwargs` collects
them by walking these dataclasses, so a new agent argument is one field here.

Examples:
    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.structured(TrainConfig)
    >>> cfg.optim.lr, cfg.env.frame_stack
    (0.0003, 1)
    >>> OmegaConf.merge(cfg, {"optim": {"lrr": 1}})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    omegaconf.errors.ConfigKeyError: Key 'lrr' not in 'OptimConfig'
        full_key: optim.lrr
    ...
"""

from __future__ import annotations

import copy
import inspect
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, Dict, List, Optional  # noqa: UP035 (OmegaConf reads these at runtime)

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from torchrl_gruode.algorithms import get_algorithm
from torchrl_gruode.ode import DEFAULT_DT

__all__ = [
    "ALGO_CONFIGS",
    "algo_kl_weight",
    "LOGGER_CONFIGS",
    "RENAMED",
    "AlgoConfig",
    "BufferConfig",
    "CheckpointConfig",
    "EncoderConfig",
    "EnvConfig",
    "EvalConfig",
    "FramesConfig",
    "GuardConfig",
    "LoggerConfig",
    "LossConfig",
    "OptimConfig",
    "SACConfig",
    "TD3Config",
    "TrainConfig",
    "VariBADConfig",
    "WandbLoggerConfig",
    "agent_fields",
    "register_algo_config",
    "register_schemas",
    "typed_config",
    "upgrade_config",
]


def _agent(default: Any = MISSING, *, name: bool | str = True, factory=None) -> Any:
    """A field that is also a ``make_agent`` argument (``name``: its name there, when it differs)."""
    if factory is not None:
        return field(default_factory=factory, metadata={"agent": name})
    return field(default=default, metadata={"agent": name})


# --------------------------------------------------------------------------- groups
@dataclass
class FramesConfig:
    """Environment frames: the budget, the uniformly random start, the collection batch.

    Examples:
        >>> frames = FramesConfig(total=15000, init_random=1000)
        >>> frames.total, frames.init_random, frames.per_batch, frames.random_actions
        (15000, 1000, 200, 'spec')
    """

    total: int = 50000
    init_random: int = 5000
    per_batch: int = 200  # frames collected between two update phases
    # the first update phase also makes the random frames' updates (init_random x
    # updates_per_frame at once, pomdp-baselines' first iteration); False: only its batch's
    init_updates: bool = False
    # the batch that completes the random phase is followed by its updates; False: no update
    # phase until a batch the policy collected (pomdp-baselines' learner with a count of updates
    # per iteration: the meta tasks make none after their random pool)
    random_batch_updates: bool = True
    # what the random frames draw: "spec" (uniform in [-1, 1]) or "native" (uniform in the
    # task's native action bounds read as [-1, 1] units, clipped at the step, stored as drawn:
    # pomdp-baselines' and the paper's code, e.g. [-2, 2] on Pendulum, [-0.1, 0.1] on the point
    # robots; make_env's random_actions)
    random_actions: str = "spec"


@dataclass
class BufferConfig:
    """The replay buffer and how it is sampled.

    Examples:
        >>> BufferConfig().num_slices, BufferConfig().slice_len
        (64, 64)
        >>> BufferConfig(num_slices=32, slice_len=-1).slice_len  # whole stored episodes
        -1
    """

    size: int = 1_000_000  # transitions
    num_slices: int = 64  # slices per batch
    slice_len: int = 64  # steps per slice (the sampler draws one more for the targets); -1: episodes
    # pomdp-baselines' windows: starts only where a slice fits inside its episode, and a zero
    # previous action and reward at every window's first step (no effect with slice_len=-1)
    inside_episodes: bool = False
    zero_first_inputs: bool = False


@dataclass
class OptimConfig:
    """Optimiser, targets and head sizes.

    Examples:
        >>> optim = OptimConfig()
        >>> optim.lr, optim.tau, optim.gamma, optim.num_cells, optim.encoder_lr is None
        (0.0003, 0.005, 0.99, [256, 256], True)
    """

    lr: float = 3.0e-4
    encoder_lr: Optional[float] = None  # None: same as lr  # noqa: UP045
    alpha_lr: float = 3.0e-4
    decoder_lr: Optional[float] = None  # VariBAD's decoders (None: lr; VariBAD's lr_vae 1e-3)  # noqa: UP045
    tau: float = 0.005
    gamma: float = _agent(0.99)
    grad_clip: Optional[float] = None  # max gradient norm per parameter group  # noqa: UP045
    # pomdp-baselines' order: step the critic, then the actor loss on the updated critic
    # (two forward passes per update); False: one joint step (see training.Updater)
    sequential: bool = False
    num_cells: List[int] = _agent(factory=lambda: [256, 256])  # noqa: UP006
    # the heads read ReLU(W o) (actor) and ReLU(W [o, a]) (critic) next to the context, as
    # pomdp-baselines' recurrent heads; false: the raw o (and a)
    head_shortcut: bool = _agent(False)


@dataclass
class EvalConfig:
    """Deterministic evaluation episodes, every ``every_frames`` frames.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.structured(EvalConfig)
        >>> cfg.every_frames, cfg.episodes
        (5000, 5)
        >>> cfg.episodes = "many"  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        omegaconf.errors.ValidationError: Value 'many' of type 'str' could not be converted to Integer
        ...
    """

    every_frames: int = 5000
    episodes: int = 5


@dataclass
class CheckpointConfig:
    """Checkpoint cadence (also at the end; a multiple of the episode length cuts no episode).

    Examples:
        >>> CheckpointConfig().every_frames, CheckpointConfig().keep
        (10000, 1)
    """

    every_frames: int = 10000
    keep: int = 1


@dataclass
class GuardConfig:
    """The non-finite guard: updates in a row with a non-finite loss/gradient dropped before stopping.

    Examples:
        >>> GuardConfig().skip_nonfinite  # 0: the first non-finite value stops the run
        0
    """

    skip_nonfinite: int = 0


@dataclass
class EnvConfig:
    """``make_env(name, **options)``, plus the env modifiers an encoder may ask for.

    Examples:
        >>> env = EnvConfig(name="Pendulum-V-irregular", options={"prev_reward": "unscaled"})
        >>> env.name, env.options, env.frame_stack, env.full_observation
        ('Pendulum-V-irregular', {'prev_reward': 'unscaled'}, 1, False)
    """

    name: str = MISSING
    options: Dict[str, Any] = field(default_factory=dict)  # noqa: UP006
    frame_stack: int = 1  # the last k observations stacked (TD3-FPOW: conf/encoder/framestack.yaml)
    full_observation: bool = False  # the -F task (the Oracle: conf/encoder/oracle.yaml)


@dataclass
class EncoderConfig:
    """The context encoders (``conf/encoder/``): every option's base; a file names its ``core``.

    Examples:
        >>> enc = EncoderConfig(name="gruode", core="gruode", steps=3)
        >>> enc.inputs, enc.method, enc.steps, enc.hidden_size, enc.context_size
        ('oar', 'euler', 3, 128, 64)
        >>> from dataclasses import fields
        >>> next(f.metadata["agent"] for f in fields(EncoderConfig) if f.name == "core")  # make_agent's name
        'encoder'
    """

    name: str = MISSING  # the variant's label (run folders, plots)
    core: str = _agent(name="encoder")  # a registered core: gruode | gru | lstm | mlp | yours
    inputs: str = _agent("oar")  # o: observation, a: previous action, r: previous reward, d: dt
    hidden_size: int = _agent(128)  # each env's task family (conf/task_family/) sets the sizes
    context_size: int = _agent(64)
    features: str = _agent("params")  # how actor/critic read the context: params | mean | sample | hidden
    method: str = _agent("euler")  # euler | midpoint | heun | rk4 | dopri5
    steps: int = _agent(1)  # solver sub-steps per interval
    dt: float = _agent(DEFAULT_DT)  # constant interval on regular tasks (paper: 0.1)
    use_env_dt: bool = False  # read the env's per-step interval instead (irregular tasks)
    shared: bool = _agent(False, name="shared_encoder")  # one encoder for actor and critic
    initial_state: str = _agent("zero")  # state at a slice start: zero | stored
    burn_in: int = _agent(0)  # steps of burn-in before each slice
    observation_embedding: int = _agent(32)  # 0 for action or reward: that input is not fed
    action_embedding: int = _agent(16)
    reward_embedding: int = _agent(16)


@dataclass
class LossConfig:
    """The context KL term added to the algorithm's loss, and the target encoders.

    Examples:
        >>> loss = LossConfig(kl_weight=0.5)
        >>> loss.kl_weight, loss.kl_prior, loss.kl_reduction, loss.target_encoders
        (0.5, 'previous', 'sum', True)
        >>> LossConfig().kl_weight  # resolved from algo.name when the config is composed
        '${algo_kl_weight:${algo.name}}'
    """

    # lambda; 0: no KL term; by default the algorithm's (Algorithm.default_kl_weight: the
    # paper's 0.5 for SAC, TD3 and the others; 0 for RL2 and SLAC, whose papers have none)
    kl_weight: float = _agent("${algo_kl_weight:${algo.name}}")
    kl_prior: str = _agent("previous")  # previous | standard
    kl_reduction: str = _agent("sum")  # sum over time | mean
    target_encoders: bool = _agent(True)  # target critic (TD3: and actor) keep a Polyak copy


@dataclass
class AlgoConfig:
    """The algorithm (``conf/algo/``): its name and the updates between two actor updates.

    Examples:
        >>> AlgoConfig(name="sac").policy_delay, issubclass(ALGO_CONFIGS["td3"], AlgoConfig)
        (1, True)
    """

    name: str = _agent(name="algo")
    policy_delay: int = 1


def _option(algo: str, option: str) -> Any:
    """An algorithm option's default, where it is stated: its class's ``__init__``."""
    return inspect.signature(get_algorithm(algo).__init__).parameters[option].default


@dataclass
class SACConfig(AlgoConfig):
    """SAC (paper Table 3): automatic entropy tuning from ``alpha_init`` (default: ``SAC``'s), or
    the coefficient fixed at it (``fixed_alpha``).

    Examples:
        >>> from torchrl_gruode.algorithms import SAC
        >>> sac = SACConfig()
        >>> sac.name, sac.alpha_init == SAC().alpha_init, sac.fixed_alpha, sac.policy_delay
        ('sac', True, False, 1)
    """

    name: str = _agent("sac", name="algo")
    alpha_init: float = _agent(_option("sac", "alpha_init"))
    fixed_alpha: bool = _agent(_option("sac", "fixed_alpha"))  # true: alpha stays alpha_init (PEARL's, BOReL's SAC)


@dataclass
class TD3Config(AlgoConfig):
    """TD3 (paper Table 3): exploration noise, clipped target noise (defaults: ``TD3``'s), a delayed actor.

    Examples:
        >>> td3 = TD3Config()
        >>> td3.name, td3.policy_delay, td3.actor_q
        ('td3', 2, 'first')
        >>> TD3Config(policy_delay=1).policy_delay  # RMF's TD3: actor and targets every update
        1
    """

    name: str = _agent("td3", name="algo")
    exploration_noise: float = _agent(_option("td3", "exploration_noise"))
    policy_noise: float = _agent(_option("td3", "policy_noise"))
    noise_clip: float = _agent(_option("td3", "noise_clip"))
    actor_q: str = _agent(_option("td3", "actor_q"))  # first (Q1) | min (min(Q1, Q2))
    policy_delay: int = 2


@dataclass
class VariBADConfig(SACConfig):
    """Off-policy VariBAD (BOReL): SAC on the belief, decoders trained by the ELBO (defaults:
    ``VariBAD``'s; its KL weight is ``loss.kl_weight``: BOReL's point robot 0.1, VariBAD's 1.0 there and 0.1 on HalfCheetahDir).

    Examples:
        >>> vb = VariBADConfig()
        >>> vb.name, vb.rew_pred_type, vb.vae_updates_per_batch is None
        ('varibad', 'deterministic', True)
    """

    name: str = _agent("varibad", name="algo")
    reward_decoder_layers: List[int] = _agent(  # noqa: UP006
        factory=lambda: _option("varibad", "reward_decoder_layers")
    )
    rew_pred_type: str = _agent(_option("varibad", "rew_pred_type"))  # deterministic | gaussian
    rew_loss_coeff: float = _agent(_option("varibad", "rew_loss_coeff"))
    input_prev_state: bool = _agent(_option("varibad", "input_prev_state"))  # reward decoder reads s_t
    input_action: bool = _agent(_option("varibad", "input_action"))  # and a_t
    decode_state: bool = _agent(_option("varibad", "decode_state"))  # p(s_{t+1} | s_t, a_t, m)
    state_decoder_layers: List[int] = _agent(  # noqa: UP006
        factory=lambda: _option("varibad", "state_decoder_layers")
    )
    state_pred_type: str = _agent(_option("varibad", "state_pred_type"))
    state_loss_coeff: float = _agent(_option("varibad", "state_loss_coeff"))
    decode_only_past: bool = _agent(_option("varibad", "decode_only_past"))
    sample_latent: bool = _agent(_option("varibad", "sample_latent"))  # False: decode the mean
    subsample_elbos: Optional[int] = _agent(_option("varibad", "subsample_elbos"))  # noqa: UP045
    subsample_decodes: Optional[int] = _agent(_option("varibad", "subsample_decodes"))  # noqa: UP045
    avg_reconstruction_terms: bool = _agent(_option("varibad", "avg_reconstruction_terms"))  # BOReL's: true
    rescale_subsample: bool = _agent(_option("varibad", "rescale_subsample"))  # false: VariBAD's plain sums
    # null: the ELBO with every SAC update; n: n ELBO steps after each batch's SAC updates (BOReL's 25)
    vae_updates_per_batch: Optional[int] = _agent(_option("varibad", "vae_updates_per_batch"))  # noqa: UP045


@dataclass
class LoggerConfig:
    """A TorchRL logger (``conf/logger/``); fields other than ``backend`` go to ``make_logger``.

    Examples:
        >>> sorted(LOGGER_CONFIGS), LOGGER_CONFIGS["csv"].backend
        (['csv', 'none', 'tensorboard', 'wandb'], 'csv')
    """

    backend: str = MISSING


@dataclass
class WandbLoggerConfig(LoggerConfig):
    """Weights & Biases, offline by default (no network needed); needs the ``log`` extra.

    Examples:
        >>> wandb = WandbLoggerConfig()
        >>> wandb.backend, wandb.offline, wandb.project
        ('wandb', True, 'torchrl_gruode')
    """

    backend: str = "wandb"
    offline: bool = True
    project: str = "torchrl_gruode"


@dataclass
class TrainConfig:
    """The root of ``conf/train.yaml``: run options and one node per group.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.structured(TrainConfig(seed=3))
        >>> cfg.seed, cfg.precision, cfg.updates_per_frame, cfg.buffer.slice_len
        (3, 'fp32', 1.0, 64)
    """

    seed: int = 0
    device: str = _agent("cpu")
    resume: Any = False  # true: continue from <run dir>/checkpoints (error if none); auto: if any
    compile: bool = False  # torch.compile the encoders' scans (eager is as fast on CPU: see Updater)
    init: str = _agent("torch")  # network initialisation: torch | pomdp_baselines | varibad
    precision: str = "fp32"  # fp32, or bf16: the update's matrix products in bf16
    allocator: str = "retain"  # retain: glibc keeps freed memory (no page faults per update); system
    progress: bool = True  # progress bar
    updates_per_frame: float = 1.0  # gradient updates per collected frame (after init_random)
    log_every_updates: int = 100
    frames: FramesConfig = field(default_factory=FramesConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)


#: Each algorithm's schema, by ``algo.name`` (``conf/algo/<name>.yaml`` inherits ``base_<name>``).
ALGO_CONFIGS: dict[str, type[AlgoConfig]] = {
    "sac": SACConfig, "td3": TD3Config, "varibad": VariBADConfig,
}  # fmt: skip

#: Each logger backend's schema (``conf/logger/<backend>.yaml`` inherits ``base_<backend>``).
LOGGER_CONFIGS: dict[str, LoggerConfig] = {
    "csv": LoggerConfig(backend="csv"),
    "tensorboard": LoggerConfig(backend="tensorboard"),
    "wandb": WandbLoggerConfig(),
    "none": LoggerConfig(backend="none"),
}

#: Keys moved since earlier runs were recorded: old dotted key -> new dotted key.
RENAMED: dict[str, str] = {
    "encoder.frame_stack": "env.frame_stack",
    "encoder.full_observation": "env.full_observation",
    "encoder.kl_weight": "loss.kl_weight",
    "encoder.kl_prior": "loss.kl_prior",
    "encoder.kl_reduction": "loss.kl_reduction",
    "encoder.target_encoders": "loss.target_encoders",
}

#: Keys added since earlier runs were recorded, each with the value that gives the behaviour
#: from before it existed (an ``algo`` key: for that algorithm's runs only): ``(algorithm or
#: None, dotted key, value)``. A saved config without such a key reads it so (a default that
#: changed the behaviour, as SLAC's ``activation``, must not be assumed for older runs).
ADDED: tuple[tuple[str | None, str, Any], ...] = (
    (None, "frames.random_batch_updates", True),
    ("slac", "algo.activation", "relu"),
    ("slac", "algo.decode_from", "posterior"),
    ("vrm", "algo.separate_scale_nets", False),
    ("vrm", "algo.heads_read_reward", False),
    ("pearl", "algo.reward_scale", 1.0),
    ("varibad", "algo.rescale_subsample", True),
    ("varibad_ppo", "algo.rescale_subsample", True),
    *((algo, f"algo.{key}", value) for algo in ("rl2", "varibad_ppo") for key, value in (
        ("head_activation", "relu"), ("advantage_scope", "minibatch"), ("advantage_cut", "trial"),
        ("rollout_len", None), ("heads_read_observation", True), ("context_relu", False),
        ("head_observation_embedding", None), ("head_context_embedding", None),
    )),
    ("varibad_ppo", "algo.minibatches_of", "trials"),
    ("varibad_ppo", "algo.tbptt", None),
    ("varibad_ppo", "algo.normalize_inputs", False),  # before 364ab41
    ("varibad_ppo", "algo.size_vae_buffer", 0),  # before 1e34acc: the ELBO with each PPO minibatch
    *((algo, "algo.fixed_alpha", False) for algo in ("sac", "pearl", "varibad", "vrm", "slac")),
)
#: Env options added since earlier runs were recorded, each with the value that gives the
#: behaviour from before it: ``(task names, option, value)``. SemiCircle's task set came from one
#: fixed generator before it came from the run's seed (``env.options.task_seed``).
ENV_ADDED: tuple[tuple[tuple[str, ...], str, Any], ...] = (
    (("SemiCircle", "SemiCircle-F"), "task_seed", None),
)


def register_algo_config(schema: type[AlgoConfig], store: ConfigStore | None = None) -> type[AlgoConfig]:
    """Make an algorithm's config schema known: ``algo.name=<its name>`` configs are typed by it.

    Its ``name`` default is the algorithm's registered name; its fields marked ``agent``
    reach ``make_agent``. A ``conf/algo/<name>.yaml`` (or a config dir on Hydra's search
    path) then starts its defaults list with ``base_<name>``.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class ToyConfig(AlgoConfig):
        ...     name: str = _agent("toy", name="algo")
        >>> register_algo_config(ToyConfig) is ToyConfig and "toy" in ALGO_CONFIGS
        True
        >>> _ = ALGO_CONFIGS.pop("toy")
    """
    name = schema().name
    ALGO_CONFIGS[name] = schema
    (ConfigStore.instance() if store is None else store).store(
        group="algo", name=f"base_{name}", node=schema
    )
    return schema


def register_schemas(store: ConfigStore | None = None) -> ConfigStore:
    """Store the schemas under the names the YAML defaults lists use (done on import).

    Examples:
        >>> store = register_schemas()
        >>> {"base_sac.yaml", "base_td3.yaml"} <= set(store.list("algo"))
        True
    """
    store = ConfigStore.instance() if store is None else store
    store.store(name="base_train", node=TrainConfig)
    store.store(group="encoder", name="base_encoder", node=EncoderConfig)
    for name, schema in ALGO_CONFIGS.items():
        store.store(group="algo", name=f"base_{name}", node=schema)
    for name, node in LOGGER_CONFIGS.items():
        store.store(group="logger", name=f"base_{name}", node=node)
    return store


def upgrade_config(config: dict) -> dict:
    """A copy of a plain config dict with the keys of :data:`RENAMED` moved to their new place and
    those of :data:`ADDED` it lacks at their values from before they existed.

    Configs saved by earlier runs (checkpoints, ``run_info.json``) then compare
    and rebuild like new ones (the same agent, the same loop); a config already in the new
    layout is unchanged.

    Examples:
        >>> upgrade_config({"encoder": {"name": "framestack", "frame_stack": 3}, "env": {"name": "X"}})
        {'encoder': {'name': 'framestack'}, 'env': {'name': 'X', 'frame_stack': 3}}
        >>> old = upgrade_config({"algo": {"name": "slac"}, "frames": {"total": 10}})
        >>> old["algo"]["activation"], old["frames"]["random_batch_updates"]
        ('relu', True)
        >>> upgrade_config({"env": {"name": "SemiCircle", "options": {}}})["env"]["options"]
        {'task_seed': None}
    """
    config = copy.deepcopy(config)
    for old, new in RENAMED.items():
        (old_group, old_key), (new_group, new_key) = old.split("."), new.split(".")
        source = config.get(old_group)
        if isinstance(source, dict) and old_key in source:
            value = source.pop(old_key)
            config.setdefault(new_group, {}).setdefault(new_key, value)
    algo = (config.get("algo") or {}).get("name")
    for owner, dotted, value in ADDED:
        group, key = dotted.split(".")
        if isinstance(config.get(group), dict) and (owner is None or owner == algo):
            config[group].setdefault(key, value)
    env = config.get("env")
    if isinstance(env, dict):
        for names, key, value in ENV_ADDED:
            if env.get("name") in names:
                if not isinstance(env.get("options"), dict):
                    env["options"] = {}
                env["options"].setdefault(key, value)
    return config


def typed_config(config: DictConfig | dict) -> DictConfig:
    """A train config checked against the schema: as composed, or a plain (saved) dict upgraded and merged.

    Raises:
        ValueError: ``algo.name`` or ``logger.backend`` names no schema.

    Examples:
        >>> cfg = typed_config({"algo": {"name": "td3"}, "encoder": {"name": "gru", "core": "gru"},
        ...                     "env": {"name": "Pendulum-V"}})
        >>> cfg.algo.policy_delay, cfg.encoder.hidden_size, OmegaConf.get_type(cfg.algo).__name__
        (2, 128, 'TD3Config')
    """
    if isinstance(config, DictConfig) and OmegaConf.get_type(config) is TrainConfig:
        return config
    if isinstance(config, DictConfig):
        config = OmegaConf.to_container(config, resolve=True)
    config = upgrade_config(dict(config))
    base = OmegaConf.structured(TrainConfig)
    algo = (config.get("algo") or {}).get("name", "sac")
    if algo not in ALGO_CONFIGS:
        raise ValueError(f"unknown algo.name={algo!r}; choose one of {tuple(ALGO_CONFIGS)}")
    backend = (config.get("logger") or {}).get("backend", "csv")
    if backend not in LOGGER_CONFIGS:
        raise ValueError(f"unknown logger.backend={backend!r}; choose one of {tuple(LOGGER_CONFIGS)}")
    base.algo = OmegaConf.structured(ALGO_CONFIGS[algo])
    base.logger = OmegaConf.structured(LOGGER_CONFIGS[backend])
    return OmegaConf.merge(base, config)


def agent_fields(node: DictConfig, prefix: str = "") -> dict[str, Any]:
    """The ``make_agent`` arguments a typed config node holds (fields marked ``agent``), nested nodes too.

    Lists become tuples. ``prefix`` is the node's dotted key (for error messages).

    Raises:
        ValueError: an ``agent`` field is missing (``???``).

    Examples:
        >>> agent_fields(OmegaConf.structured(OptimConfig))
        {'gamma': 0.99, 'num_cells': (256, 256), 'head_shortcut': False}
        >>> agent_fields(OmegaConf.structured(EncoderConfig), "encoder")
        Traceback (most recent call last):
        ...
        ValueError: encoder.core is missing: give it a value
    """
    schema = OmegaConf.get_type(node)
    out: dict[str, Any] = {}
    if not is_dataclass(schema):
        return out
    for f in fields(schema):
        key = f"{prefix}.{f.name}" if prefix else f.name
        if OmegaConf.is_missing(node, f.name):
            if f.metadata.get("agent"):
                raise ValueError(f"{key} is missing: give it a value")
            continue
        value = node[f.name]
        if isinstance(value, DictConfig):
            out.update(agent_fields(value, key))
        elif f.metadata.get("agent"):
            name = f.name if f.metadata["agent"] is True else f.metadata["agent"]
            value = OmegaConf.to_container(value) if OmegaConf.is_config(value) else value
            out[name] = tuple(value) if isinstance(value, list) else value
    return out


def algo_kl_weight(name: str) -> float:
    """The ``${algo_kl_weight:<algo>}`` resolver, ``loss.kl_weight``'s default: that algorithm's
    ``default_kl_weight`` (registered on import, with the schemas).

    Examples:
        >>> algo_kl_weight("sac"), algo_kl_weight("rl2")
        (0.5, 0.0)
    """
    return float(get_algorithm(name).default_kl_weight)


if not OmegaConf.has_resolver("algo_kl_weight"):
    OmegaConf.register_new_resolver("algo_kl_weight", algo_kl_weight)
register_schemas()
