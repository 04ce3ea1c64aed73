"""Record what a policy's context holds along deterministic episodes (the probe's data).

Examples:
    >>> from torchrl_gruode.agents import make_agent
    >>> from torchrl_gruode.training import make_task_env
    >>> env = make_task_env("Pendulum-P", seed=0, expose_state=True)
    >>> agent = make_agent(2, 1, hidden_size=8, context_size=3, action_spec=env.action_spec)
    >>> for p in agent.primers:
    ...     env = env.append_transform(p.clone())
    >>> out = collect(agent.policy, env, episodes=2, max_steps=4)
    >>> sorted(out)
    ['episode', 'observation', 'previous_action', 'returns', 'reward', 'state', 'z']
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

__all__ = ["collect"]


@torch.no_grad()
def collect(
    policy: Any,
    env: Any,
    *,
    episodes: int,
    max_steps: int,
    context_key: str = "actor_context_loc",
) -> dict[str, Any]:
    """Play ``episodes`` deterministic episodes; return per-step arrays and episode returns.

    Row t holds ``z`` (the context the policy computed from the history up to o_t),
    ``state`` (the env's full observation, under ``expose_state=True``),
    ``observation`` (o_t), ``previous_action`` (a_(t-1), zero at an episode start),
    ``reward`` (r_t, received on arriving at o_t, zero at a start) and ``episode``;
    ``returns`` holds each episode's return.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> from torchrl_gruode.training import make_task_env
        >>> env = make_task_env("Pendulum-P", seed=0, expose_state=True)
        >>> agent = make_agent(2, 1, hidden_size=8, context_size=3, action_spec=env.action_spec)
        >>> for p in agent.primers:
        ...     env = env.append_transform(p.clone())
        >>> out = collect(agent.policy, env, episodes=2, max_steps=5)
        >>> out["z"].shape, out["state"].shape, out["episode"].tolist()
        ((10, 3), (10, 3), [0, 0, 0, 0, 0, 1, 1, 1, 1, 1])
        >>> bool((out["previous_action"][[0, 5]] == 0).all() and (out["reward"][[0, 5]] == 0).all())
        True
    """
    from torchrl.envs import ExplorationType, set_exploration_type

    if episodes < 1 or max_steps < 1:
        raise ValueError(f"episodes and max_steps must be >= 1, got {episodes}, {max_steps}")
    keys = ("z", "state", "observation", "previous_action", "reward", "episode")
    rows: dict[str, list] = {k: [] for k in keys}
    returns = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for i in range(episodes):
            traj = env.rollout(max_steps, policy, auto_reset=True, break_when_any_done=True)
            n = len(traj)
            if context_key not in traj.keys(True, True):
                raise ValueError(f"context_key={context_key!r} is not in the policy's rollout; it has "
                                 f"{sorted(map(str, traj.keys(True, True)))}")  # fmt: skip
            action = traj.get("action").reshape(n, -1).numpy()
            reward = traj.get(("next", "reward")).reshape(n, -1).numpy()
            rows["z"].append(traj.get(context_key).reshape(n, -1).numpy())
            rows["state"].append(traj.get("state").reshape(n, -1).numpy())
            rows["observation"].append(traj.get("observation").reshape(n, -1).numpy())
            rows["previous_action"].append(np.concatenate([np.zeros_like(action[:1]), action[:-1]]))
            rows["reward"].append(np.concatenate([np.zeros_like(reward[:1]), reward[:-1]]))
            rows["episode"].append(np.full(n, i))
            returns.append(float(reward.sum()))
    out: dict[str, Any] = {k: np.concatenate(v) for k, v in rows.items()}
    for k in keys[:-1]:
        out[k] = out[k].astype(np.float64)
    out["returns"] = returns
    return out
