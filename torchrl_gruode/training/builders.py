"""Factories the recipes call: envs with the policy's primers, the replay buffer, the optimiser, the update.

Each takes explicit arguments (the recipes unpack their config into them), so
tests can call them without Hydra.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.objectives import SoftUpdate

from torchrl_gruode.agents import Agent
from torchrl_gruode.envs import make_env

__all__ = [
    "task_name",
    "make_task_env",
    "make_replay_buffer",
    "stored_keys",
    "make_optimizer",
    "Updater",
]

TRAJ_KEY = ("collector", "traj_ids")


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
    keys = {"action", "is_init", TRAJ_KEY}
    keys |= {("next", k) for k in ("reward", "done", "terminated", "truncated")}
    for enc in agent.encoders:
        keys |= {k for k in enc.in_keys if k not in enc.state_keys}
        if enc.initial_state == "stored":
            keys |= set(enc.state_keys)
    return sorted(keys, key=str)


def make_replay_buffer(
    *, size: int, num_slices: int, slice_len: int, burn_in: int = 0, device: str = "cpu"
) -> TensorDictReplayBuffer:
    """A TorchRL replay buffer sampling ``[num_slices, burn_in + slice_len + 1]`` windows.

    Windows start at any step of a stored episode (``span`` on the right);
    episodes shorter than a window are kept and padded, with
    ``("collector", "mask")`` False on the padding (``strict_length=False``).
    The extra step gives the last training step its next step.

    Examples:
        >>> rb = make_replay_buffer(size=1000, num_slices=4, slice_len=8)
        >>> rb.batch_size
        36
    """
    window = burn_in + slice_len + 1
    sampler = SliceSampler(
        slice_len=window,
        traj_key=TRAJ_KEY,
        strict_length=False,
        span=(False, True),
        output_layout="batch_time",
    )
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(int(size), device=device),
        sampler=sampler,
        batch_size=num_slices * window,
    )


def make_optimizer(
    agent: Agent, *, lr: float, encoder_lr: float | None = None, alpha_lr: float | None = None
) -> torch.optim.Adam:
    """One Adam with a parameter group per role (actor, critic, encoders, alpha).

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
    }
    param_groups = [
        {"params": params, "lr": rates[name], "name": name} for name, params in groups.items() if params
    ]
    return torch.optim.Adam(param_groups)


def _grad_norm(params: Iterable[nn.Parameter], max_norm: float | None) -> torch.Tensor:
    params = list(params)
    with_grad = [p for p in params if p.grad is not None]
    if not with_grad:
        return torch.zeros((), device=params[0].device if params else None)
    params = with_grad
    return nn.utils.clip_grad_norm_(params, math.inf if max_norm is None else max_norm)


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
        compile: wrap the loss computation in ``torch.compile``.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> agent = make_agent(3, 1, hidden_size=8)
        >>> updater = Updater(agent, make_optimizer(agent, lr=3e-4))
        >>> updater.num_updates
        0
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
    ):
        if policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got policy_delay={policy_delay}")
        self.agent = agent
        self.optimizer = optimizer
        self.target_updater = SoftUpdate(agent.loss, tau=tau)
        self.grad_clip = grad_clip
        self.policy_delay = policy_delay
        self.num_updates = 0
        self._losses = agent.loss.losses
        if compile:
            self._losses = torch.compile(self._losses)

    def step(self, batch: TensorDictBase) -> TensorDict:
        """One update on a ``[slices, time]`` batch; returns the logged metrics (detached)."""
        actor = self.num_updates % self.policy_delay == 0
        out = self._losses(batch, actor=actor)
        total = sum(out[k] for k in out.keys() if k.startswith("loss_"))
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        metrics = out.detach()
        for group in self.optimizer.param_groups:
            metrics[f"grad_norm_{group['name']}"] = _grad_norm(group["params"], self.grad_clip)
        self.optimizer.step()
        if actor:  # TD3 updates its targets with the actor; SAC every step
            self.target_updater.step()
        self.num_updates += 1
        return metrics
