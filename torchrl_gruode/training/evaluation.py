"""Deterministic evaluation of a (recurrent) policy over whole episodes."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

__all__ = ["evaluate"]


@torch.no_grad()
def evaluate(
    policy: TensorDictModuleBase,
    env: EnvBase,
    *,
    episodes: int,
    max_steps: int,
    deterministic: bool = True,
) -> list[float]:
    """Run ``episodes`` episodes and return their returns (the sum of ``("next", "reward")``).

    Each episode starts with ``env.reset()``, so the recurrent state starts from
    the primer's zeros (and, on meta-RL tasks, a task's rollouts share one
    episode, so the state is carried across them). The policy runs in sequential
    mode at the env's batch size (1 env here, whatever the training batch was).

    Args:
        policy: the policy (encoder + actor head).
        env: an env with the policy's primers appended.

    Keyword Args:
        episodes: how many episodes.
        max_steps: an upper bound on episode length (the env truncates first).
        deterministic: act with the distribution's mode/mean (no exploration noise).

    Examples:
        >>> from torchrl.envs import GymEnv
        >>> from torchrl.envs.utils import RandomPolicy
        >>> env = GymEnv("Pendulum-v1", max_episode_steps=10)
        >>> returns = evaluate(RandomPolicy(env.action_spec), env, episodes=2, max_steps=10)
        >>> len(returns)
        2
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got episodes={episodes}")
    mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    returns = []
    with set_exploration_type(mode):
        for _ in range(episodes):
            traj = env.rollout(max_steps, policy, auto_reset=True, break_when_any_done=True)
            returns.append(float(traj.get(("next", "reward")).sum()))
    return returns
