"""Factories the recipes call: envs with the policy's primers, the replay buffer, the optimiser, the update.

Each takes explicit arguments (the recipes unpack their config into them), so
tests can call them without Hydra.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer
from torchrl.envs import EnvBase

from torchrl_gruode import keys
from torchrl_gruode.agents import Agent
from torchrl_gruode.envs import make_env
from torchrl_gruode.training.window_start import ZeroWindowStart

__all__ = [
    "task_name",
    "make_task_env",
    "make_replay_buffer",
    "EpisodeReplayBuffer",
    "trim_padding",
    "stored_keys",
    "make_optimizer",
    "PRECISIONS",
    "bf16_supported",
    "resolve_precision",
    "Updater",
]

TRAJ_KEY = keys.TRAJ_IDS
MASK_KEY = keys.MASK


def task_name(name: str, *, full_observation: bool = False) -> str:
    """The env name to build: the ``-F`` (full observation) variant for the Oracle.

    Examples:
        >>> task_name("WalkerBLT-P", full_observation=True)
        'WalkerBLT-F'
        >>> task_name("SemiCircle", full_observation=True)
        'SemiCircle-F'
        >>> task_name("Pendulum-V")
        'Pendulum-V'
    """
    if not full_observation:
        return name
    if name.endswith("-F"):
        return name
    if name.endswith(("-P", "-V")):
        return name[:-2] + "-F"
    return name + "-F"


def make_task_env(name: str, *, seed: int, agent: Agent | None = None, **options) -> EnvBase:
    """``make_env(name, seed=seed, **options)`` with the agent's primers appended.

    Examples:
        >>> env = make_task_env("Pendulum-V", seed=0)
        >>> env.reset()["observation"].shape
        torch.Size([1])
    """
    env = make_env(name, seed=seed, **options)
    if agent is not None:
        for primer in agent.primers:
            env.append_transform(primer.clone())
    return env


def stored_keys(agent: Agent) -> list:
    """The keys a training update reads: what the replay buffer keeps of each frame.

    Observations are kept once (the collector runs with ``compact_obs=True``);
    the encoders' states only when a slice starts from the stored state.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> keys = stored_keys(make_agent(3, 1, hidden_size=8))
        >>> "observation" in keys and ("next", "observation") not in keys
        True
    """
    stored = {keys.ACTION, keys.IS_INIT, TRAJ_KEY, keys.GOAL_REACHED, keys.TASK_ID}  # the last two where the task has them
    stored |= {("next", k) for k in (keys.REWARD, keys.DONE, keys.TERMINATED, keys.TRUNCATED)}
    for enc in agent.encoders:
        stored |= {k for k in enc.in_keys if k not in enc.state_keys}
        if enc.initial_state == "stored":
            stored |= set(enc.state_keys)
    return sorted(stored, key=str)


def make_replay_buffer(
    *,
    size: int,
    num_slices: int,
    slice_len: int,
    burn_in: int = 0,
    device: str = "cpu",
    max_episode_steps: int | None = None,
    inside_episodes: bool = False,
    zero_first_inputs: bool = False,
) -> TensorDictReplayBuffer:
    """A TorchRL replay buffer sampling ``[num_slices, window]`` batches of slices or whole episodes.

    ``slice_len >= 1``: windows of ``burn_in + slice_len + 1`` steps that start at
    any step of a stored episode (``span`` on the right); episodes shorter than a
    window are kept and padded, with ``("collector", "mask")`` False on the padding
    (``strict_length=False``). The extra step gives the last training step its next step.

    ``slice_len=-1``: whole episodes (the authors' ``sampled_seq_len: -1``). Each
    window is one stored episode from its first step, drawn uniformly over the
    stored episodes: TorchRL's ``SliceSampler`` with a window of
    ``max_episode_steps + 1`` steps, longer than any episode, and no span, so
    every window starts at 0 and holds the whole episode. The batch is then cut to
    its longest episode (:func:`trim_padding`); the rest is padding, masked.
    Without compact observations' final next step, the last step of a truncated
    episode has no next step in the window: the losses leave it out, as for a slice.

    Keyword Args:
        size: transitions the buffer holds.
        num_slices: windows per batch.
        slice_len: training steps per window (>= 1), or -1 for whole episodes.
        burn_in: steps before each slice that only warm the encoders (0 with
            whole episodes, which start from the episode's zero state).
        device: the storage's device.
        max_episode_steps: the env's episode length (``env_info(name)["max_steps"]``);
            required with ``slice_len=-1``.
        inside_episodes: windows start only where they fit inside their episode
            (no ``span``; pomdp-baselines' valid starts); an episode shorter than a
            window is still sampled whole, padded. False (default): any start.
        zero_first_inputs: zero the previous action and reward at each window's
            first step, as pomdp-baselines builds its windows
            (:class:`~torchrl_gruode.training.window_start.ZeroWindowStart`).

    Examples:
        >>> rb = make_replay_buffer(size=1000, num_slices=4, slice_len=8)
        >>> rb.batch_size
        36
        >>> make_replay_buffer(size=1000, num_slices=4, slice_len=-1, max_episode_steps=200).batch_size
        804
        >>> make_replay_buffer(size=1000, num_slices=4, slice_len=-1)
        Traceback (most recent call last):
        ...
        ValueError: slice_len=-1 (whole episodes) needs max_episode_steps, the env's episode length (env_info(name)['max_steps']); got max_episode_steps=None
    """
    for key, value in (("size", size), ("num_slices", num_slices)):
        if int(value) < 1:
            raise ValueError(f"{key} must be >= 1, got {key}={value}")
    if int(burn_in) < 0:
        raise ValueError(f"burn_in must be >= 0, got burn_in={burn_in}")
    whole_episodes = int(slice_len) == -1
    if whole_episodes:
        if max_episode_steps is None or int(max_episode_steps) < 1:
            raise ValueError(
                "slice_len=-1 (whole episodes) needs max_episode_steps, the env's episode "
                "length (env_info(name)['max_steps']); got "
                f"max_episode_steps={max_episode_steps}"
            )
        if int(burn_in) != 0:
            raise ValueError(
                f"burn_in={burn_in} cannot be used with slice_len=-1: whole episodes start at "
                "the episode's first step, where the state is zero; use burn_in=0"
            )
        window = int(max_episode_steps) + 1
    elif int(slice_len) >= 1:
        window = int(burn_in) + int(slice_len) + 1
    else:
        raise ValueError(
            f"slice_len must be >= 1 (steps per slice) or -1 (whole episodes), got slice_len={slice_len}"
        )
    sampler = SliceSampler(
        slice_len=window,
        traj_key=TRAJ_KEY,
        strict_length=False,
        # whole episodes: no span, so that the window (longer than any episode) starts at 0
        span=False if whole_episodes or inside_episodes else (False, True),
        output_layout="batch_time",
    )
    cls = EpisodeReplayBuffer if whole_episodes else TensorDictReplayBuffer
    return cls(
        storage=LazyTensorStorage(int(size), device=device),
        sampler=sampler,
        batch_size=int(num_slices) * window,
        transform=ZeroWindowStart() if zero_first_inputs else None,
    )


class EpisodeReplayBuffer(TensorDictReplayBuffer):
    """TorchRL's ``TensorDictReplayBuffer`` whose samples are cut to their longest episode.

    Built by :func:`make_replay_buffer` with ``slice_len=-1``: the sampler pads every
    episode to ``max_episode_steps + 1`` steps; :meth:`sample` then drops the time
    steps that are padding in every window (:func:`trim_padding`), so a batch of
    short episodes costs what its longest episode costs. The mask (and the
    sampler's ``index``) only exist once TorchRL's ``sample`` has attached the
    sample's info, hence a method here rather than a buffer transform.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rb = make_replay_buffer(size=100, num_slices=2, slice_len=-1, max_episode_steps=10)
        >>> steps = TensorDict({("collector", "traj_ids"): torch.tensor([0, 0, 0, 1, 1]),
        ...                     "is_init": torch.tensor([[1], [0], [0], [1], [0]]).bool()}, [5])
        >>> _ = rb.extend(steps)
        >>> batch = rb.sample()
        >>> batch.shape[0], batch.shape[1] <= 3, bool(batch["is_init"][:, 0].all())
        (2, True, True)
    """

    def sample(self, batch_size: int | None = None, return_info: bool = False, **kwargs):
        """A batch of whole episodes, ``[episodes, longest]``, masked (see :func:`trim_padding`)."""
        out = super().sample(batch_size, return_info=return_info, **kwargs)
        if return_info:
            data, info = out
            return trim_padding(data), info
        return trim_padding(out)


def trim_padding(batch: TensorDictBase) -> TensorDictBase:
    """Cut a ``[slices, time]`` batch after its last real step (``("collector", "mask")``).

    Time steps that are padding in every slice carry nothing a loss reads; cutting
    them pads a batch of whole episodes to its longest episode only.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> mask = torch.tensor([[True, True, False, False], [True, False, False, False]])
        >>> td = TensorDict({("collector", "mask"): mask, "x": torch.ones(2, 4)}, [2, 4])
        >>> trim_padding(td).shape
        torch.Size([2, 2])
    """
    mask = batch.get(MASK_KEY, None)
    if mask is None or batch.ndim != 2:
        return batch
    real = mask.reshape(batch.shape).any(0).nonzero()
    length = int(real[-1]) + 1 if real.numel() else 1
    return batch[:, :length] if length < batch.shape[1] else batch


def make_optimizer(
    agent: Agent,
    *,
    lr: float,
    encoder_lr: float | None = None,
    alpha_lr: float | None = None,
    decoder_lr: float | None = None,
) -> torch.optim.Adam:
    """One Adam with a parameter group per role (actor, critic, encoders, alpha; VariBAD's decoder).

    A rate left None is ``lr``; a group an algorithm adds under another name gets the rate its
    ``learning_rates()`` gives (if it has that method), else ``lr``.

    The losses are detached where roles meet (the actor loss reads detached critic
    contexts and Q parameters; the target is computed without gradients), so one
    backward of the summed losses and one step equal separate optimisers.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> opt = make_optimizer(make_agent(3, 1, hidden_size=8), lr=3e-4, encoder_lr=1e-4)
        >>> [g["name"] for g in opt.param_groups], opt.param_groups[2]["lr"]
        (['actor', 'critic', 'encoders', 'alpha'], 0.0001)
    """
    groups = agent.parameter_groups()
    rates = {
        "actor": lr,
        "critic": lr,
        "encoders": lr if encoder_lr is None else encoder_lr,
        "alpha": lr if alpha_lr is None else alpha_lr,
        "decoder": lr if decoder_lr is None else decoder_lr,
        # an algorithm's own groups at its own rates (SLAC's model: algo.model_lr)
        **getattr(agent.algorithm, "learning_rates", dict)(),
    }
    param_groups = [
        {"params": params, "lr": rates.get(name, lr), "name": name} for name, params in groups.items() if params
    ]
    return torch.optim.Adam(param_groups)


def _grad_norm(params: Iterable[nn.Parameter], max_norm: float | None) -> torch.Tensor:
    params = list(params)
    with_grad = [p for p in params if p.grad is not None]
    if not with_grad:
        return torch.zeros((), device=params[0].device if params else None)
    params = with_grad
    return nn.utils.clip_grad_norm_(params, math.inf if max_norm is None else max_norm)


#: The update's precisions: ``fp32``, or ``bf16`` matrix products under ``torch.autocast``.
PRECISIONS = ("fp32", "bf16")


def bf16_supported(device: torch.device | str = "cpu") -> bool:
    """Whether ``device`` has bf16 matrix units (CPU: AVX512-BF16 or AMX through oneDNN).

    Examples:
        >>> isinstance(bf16_supported("cpu"), bool)
        True
    """
    device = torch.device(device)
    if device.type == "cpu":
        checks = [getattr(torch.cpu, name, None)
                  for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]  # fmt: skip
        return torch.backends.mkldnn.is_available() and any(c() for c in checks if c is not None)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return False


def resolve_precision(precision: str, device: torch.device | str = "cpu") -> str:
    """The precision the update runs: ``precision``, or ``"fp32"`` (with a warning) where
    ``device`` lacks bf16 units.

    Raises:
        ValueError: ``precision`` not in :data:`PRECISIONS`.

    Examples:
        >>> resolve_precision("fp32")
        'fp32'
        >>> resolve_precision("fp16")
        Traceback (most recent call last):
        ...
        ValueError: precision='fp16' is not supported; choose one of ('fp32', 'bf16')
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision={precision!r} is not supported; choose one of {PRECISIONS}")
    if precision == "bf16" and not bf16_supported(device):
        warnings.warn(
            f"precision='bf16' asked for, but device {str(device)!r} has no bf16 matrix units "
            "(CPU: AVX512-BF16 or AMX with oneDNN; GPU: torch.cuda.is_bf16_supported()): the "
            "update falls back to precision='fp32'",
            RuntimeWarning,
            stacklevel=2,
        )
        return "fp32"
    return precision


def _to_fp32(t: torch.Tensor) -> torch.Tensor:
    return t.float() if t.is_floating_point() and t.dtype != torch.float32 else t


class Updater:
    """One gradient update: losses, one backward, clipping, the optimiser step, the target update.

    Args:
        agent: the agent (its loss computes all terms).
        optimizer: from :func:`make_optimizer`.

    Keyword Args:
        tau: Polyak rate of the target networks (and target encoders).
        grad_clip: max gradient norm per parameter group, or None (norms are
            logged either way).
        policy_delay: TD3's delayed actor (and target) update; 1 for SAC.
        compile: run each encoder's whole-window scan (``core.scan``) under
            ``torch.compile``. Measured on this project's 2-core CPU at the paper's
            sizes (GRU-ODE SAC, 64 x 65 windows, one thread): compiling the scans gives
            1.03x the eager update time, compiling the whole loss computation 1.52x (and
            a 39 s first step), so the scans are what is compiled; eager stays the
            default (the recipes' ``compile=false``).
        precision: ``"fp32"``, or ``"bf16"``: the loss computation runs under
            ``torch.autocast(dtype=torch.bfloat16)``, so the matrix products (heads,
            input projections, the GRU-ODE scan's recurrent products and weight
            gradients) run in bf16, while the master weights, the optimiser state,
            the recurrent state, the heads' outputs (Q-values, policy parameters:
            :class:`~torchrl_gruode.agents.OutputLinear`), targets and losses stay in
            fp32. Falls back to fp32 with a warning where the device has no bf16
            units (:func:`resolve_precision`).
        sequential: pomdp-baselines' order (``policies/models/policy_rnn.py``): the
            critic-side terms (value loss, critic KL) stepped first, then the actor-side
            terms computed again on the updated critic and stepped (two forward passes
            per update). Where the loss has an actor pass of its own
            (``loss.supports_actor_pass``: the recurrent SAC and TD3 losses) the second
            pass computes only what the actor terms read (the actor's and the critic's
            encoder passes, no target passes, no value loss); other losses compute all
            their terms again and the critic-side ones are dropped. ``False`` (default):
            all terms from one forward pass, one step. The roles' gradients are disjoint
            (see :func:`make_optimizer`), so the only difference is which critic the actor
            loss sees; a logged gradient norm is that of both steps' gradients together
            (``grad_clip`` clips each step's).

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> agent = make_agent(3, 1, hidden_size=8)
        >>> updater = Updater(agent, make_optimizer(agent, lr=3e-4))
        >>> updater.num_updates, updater.precision, updater.sequential
        (0, 'fp32', False)
    """

    def __init__(
        self,
        agent: Agent,
        optimizer: torch.optim.Optimizer,
        *,
        tau: float = 0.005,
        grad_clip: float | None = None,
        policy_delay: int = 1,
        compile: bool = False,
        precision: str = "fp32",
        sequential: bool = False,
    ):
        if policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got policy_delay={policy_delay}")
        param = next(agent.loss.parameters(), None)
        self.device = param.device if param is not None else torch.device("cpu")
        self.precision = resolve_precision(precision, self.device)
        self.agent = agent
        self.optimizer = optimizer
        self.target_updater = agent.make_target_updater(tau=tau)  # None: no target networks
        self.grad_clip = grad_clip
        self.policy_delay = policy_delay
        self.num_updates = 0
        self.sequential = bool(sequential)
        self._losses = agent.loss.losses
        self._actor_pass = bool(getattr(agent.loss, "supports_actor_pass", False))
        self.compiled = False  # whether any scan was compiled
        if compile:
            cores = [e.core for e in agent.encoders if hasattr(getattr(e, "core", None), "scan")]
            if not cores:
                warnings.warn(
                    f"compile=True compiles the recurrent encoders' scans (core.scan); the "
                    f"{agent.algorithm.name!r} agent's encoders have none, so nothing is compiled",
                    stacklevel=2,
                )
            for core in cores:
                core.scan = torch.compile(core.scan)
            self.compiled = bool(cores)

    def step(self, batch: TensorDictBase) -> TensorDict:
        """One update on a ``[slices, time]`` batch; returns the logged metrics (detached)."""
        actor = self.num_updates % self.policy_delay == 0
        if self.sequential and actor:
            metrics, norms = self._descend(batch, actor=False)  # the critic's step first
            second, more = self._descend(
                batch, actor=True, skip=tuple(metrics.keys()), actor_pass=self._actor_pass
            )
            metrics.update(second)
            for name, norm in more.items():  # a pass with no terms gave no norms
                norms[name] = norm if name not in norms else norms[name].square().add(norm.square()).sqrt()
        else:
            metrics, norms = self._descend(batch, actor=actor)
        for name, norm in norms.items():
            metrics[f"grad_norm_{name}"] = norm
        if actor and self.target_updater is not None:  # with the (delayed) actor update
            self.target_updater.step()
        self.num_updates += 1
        return metrics

    def step_model(self, batch: TensorDictBase, losses) -> TensorDict:
        """One optimiser step on the ``loss_*`` terms of ``losses(batch)`` (a dict or TensorDict):
        a model's own update apart from the RL updates (on-policy VariBAD's VAE update, once
        per iteration from its trial buffer). Clipped and logged as :meth:`step`; not counted
        in :attr:`num_updates` and no target update. Returns the terms (detached) and each
        group's gradient norm as ``grad_norm_<group>``.

        Examples:
            >>> import torch
            >>> from torchrl_gruode.agents import make_agent
            >>> agent = make_agent(3, 1, hidden_size=8)
            >>> updater = Updater(agent, make_optimizer(agent, lr=3e-4))
            >>> w = next(agent.actor_encoder.core.parameters())
            >>> before = w.detach().clone()
            >>> out = updater.step_model(None, lambda batch: {"loss_model": w.square().sum()})
            >>> updater.num_updates, bool((w != before).any()), float(out["loss_model"]) > 0
            (0, True, True)
            >>> sorted(k for k in out.keys() if k.startswith("grad_norm"))  # the groups it reached
            ['grad_norm_encoders']
        """
        metrics, norms = self._descend(batch, actor=True, losses=lambda b, **_: TensorDict(losses(b), batch_size=[]))
        # the groups the model's terms reach (the heads' have no gradient: no norm of 0 logged)
        reached = {g["name"] for g in self.optimizer.param_groups if any(p.grad is not None for p in g["params"])}
        for name, norm in norms.items():
            if name in reached:
                metrics[f"grad_norm_{name}"] = norm
        return metrics

    def _descend(self, batch: TensorDictBase, *, actor: bool, skip: tuple = (), actor_pass: bool = False,
                 losses=None):  # fmt: skip
        """Losses, backward of their ``loss_*`` terms (those not in ``skip``), clipping and
        one optimiser step; returns the terms (detached) and each group's gradient norm.
        ``actor_pass``: the loss's actor-side terms alone (``losses(batch, critic=False)``);
        ``losses``: another function than the loss's ``losses`` (:meth:`step_model`)."""
        kwargs = {"actor": actor, "critic": False} if actor_pass else {"actor": actor}
        losses = self._losses if losses is None else losses
        if self.precision == "bf16":
            with torch.autocast(self.device.type, dtype=torch.bfloat16):
                out = losses(batch, **kwargs)
            out = out.apply(_to_fp32)  # the losses and logged terms in fp32
        else:
            out = losses(batch, **kwargs)
        if skip:
            out = out.exclude(*skip)
        terms = [out[k] for k in out.keys() if k.startswith("loss_")]
        if not terms:  # nothing left to step (a loss that trains one part only for a while)
            return out.detach(), {}
        total = sum(terms)
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        norms = {
            group["name"]: _grad_norm(group["params"], self.grad_clip)
            for group in self.optimizer.param_groups
        }
        self.optimizer.step()  # parameters without a gradient (None) are left as they are
        return out.detach(), norms
