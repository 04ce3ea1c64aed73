"""Continuous cart-pole, the one of the paper's Table 1 (dim(a) = 1, 1000 steps).

Classic cart-pole equations (Barto, Sutton and Anderson 1983, as in gymnasium's
``CartPole-v1``) with a continuous action: ``a in [-1, 1]`` is scaled to a force
``30 * a`` newtons, the state is advanced by explicit Euler steps of ``tau = 0.02``
seconds, the episode fails when ``|x| > 2.4`` or ``|theta| > 12`` degrees, and every
step earns ``+1``. The 1000-step limit is applied by the TorchRL ``StepCounter`` (or
gymnasium's ``TimeLimit`` for the registered gymnasium id), not here.

:meth:`ContinuousCartPoleEnv.advance` integrates over any interval (sub-stepping at
``<= tau``), which is what the irregular-observation-time variant uses.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["ContinuousCartPoleEnv", "substeps"]


def substeps(duration: float, max_step: float) -> tuple[int, float]:
    """Split ``duration`` into ``n`` equal sub-steps of at most ``max_step``.

    Returns ``(n, duration / n)``.

    Examples:
        >>> substeps(0.05, 0.02)
        (3, 0.016666666666666666)
        >>> substeps(0.02, 0.02)
        (1, 0.02)
        >>> substeps(0.001, 0.02)
        (1, 0.001)
    """
    if not duration > 0:
        raise ValueError(f"duration must be > 0, got {duration}.")
    n = max(1, math.ceil(duration / max_step - 1e-9))
    return n, duration / n


class ContinuousCartPoleEnv(gym.Env):
    """Cart-pole with a continuous force in ``[-30, 30]`` N from an action in ``[-1, 1]``.

    Observation ``(x, x_dot, theta, theta_dot)`` (float32); reward ``+1`` per step;
    ``terminated`` when the cart leaves ``|x| <= 2.4`` or the pole ``|theta| <= 12 deg``.

    Args:
        force_mag: force in newtons for ``action = 1``.
        tau: Euler step in seconds (the nominal observation interval).

    Examples:
        >>> import numpy as np
        >>> env = ContinuousCartPoleEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, obs.dtype
        ((4,), dtype('float32'))
        >>> obs, reward, terminated, truncated, info = env.step(np.array([1.0], np.float32))
        >>> reward, terminated, truncated
        (1.0, False, False)
        >>> bool(obs[1] > 0)  # pushed right: the cart speeds up to the right
        True
    """

    metadata: dict[str, Any] = {"render_modes": []}

    gravity = 9.8
    masscart = 1.0
    masspole = 0.1
    length = 0.5  # half the pole's length
    x_threshold = 2.4
    theta_threshold = 12 * 2 * math.pi / 360

    def __init__(self, force_mag: float = 30.0, tau: float = 0.02) -> None:
        if not force_mag > 0 or not tau > 0:
            raise ValueError(f"force_mag and tau must be > 0, got {force_mag} and {tau}.")
        self.force_mag = float(force_mag)
        self.tau = float(tau)
        self.total_mass = self.masscart + self.masspole
        self.polemass_length = self.masspole * self.length
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32)
        self.state = np.zeros(4)

    def _euler(self, force: float, h: float) -> None:
        x, x_dot, theta, theta_dot = self.state
        costheta, sintheta = math.cos(theta), math.sin(theta)
        temp = (force + self.polemass_length * theta_dot**2 * sintheta) / self.total_mass
        thetaacc = (self.gravity * sintheta - costheta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * costheta**2 / self.total_mass)
        )
        xacc = temp - self.polemass_length * thetaacc * costheta / self.total_mass
        self.state = np.array(
            [x + h * x_dot, x_dot + h * xacc, theta + h * theta_dot, theta_dot + h * thetaacc]
        )

    def _failed(self) -> bool:
        x, _, theta, _ = self.state
        return bool(abs(x) > self.x_threshold or abs(theta) > self.theta_threshold)

    def advance(self, action: np.ndarray, duration: float) -> tuple[np.ndarray, float, bool, dict]:
        """Hold ``action`` for ``duration`` seconds (Euler sub-steps of at most ``tau``).

        Returns ``(obs, reward, terminated, info)``; ``reward`` is the reward per step
        (``1.0``), unscaled. Integration stops at the first sub-step that fails (the
        reward still counts the whole interval).

        Examples:
            >>> import numpy as np
            >>> env = ContinuousCartPoleEnv()
            >>> _ = env.reset(seed=0)
            >>> env.state = np.zeros(4)
            >>> obs, reward, terminated, info = env.advance(np.array([1.0]), 0.1)
            >>> round(float(obs[1]), 3)  # 5 sub-steps of the 29.3 m/s^2 start acceleration
            2.927
        """
        force = self.force_mag * float(np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0))
        n, h = substeps(duration, self.tau)
        terminated = False
        for _ in range(n):
            self._euler(force, h)
            if self._failed():
                terminated = True
                break
        return self.state.astype(np.float32), 1.0, terminated, {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, info = self.advance(action, self.tau)
        return obs, reward, terminated, False, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.state = self.np_random.uniform(low=-0.05, high=0.05, size=(4,))
        return self.state.astype(np.float32), {}
