"""Irregular observation times (paper section 4.4).

The interval between two observations is drawn per step and the physics integrates
over exactly that interval:

* ``"uniform"``: ``dt ~ U(0, 2 * delta]`` (mean ``delta``);
* ``"exponential"``: ``dt ~ Exp(mean = delta)``, clipped to
  ``[min_dt, max_dt]`` (defaults ``1e-3 * delta`` and ``10 * delta``; the cap keeps the
  number of integrator sub-steps bounded and moves the mean by ``< 1e-4 * delta``).

Where the interval is longer than the system's own integration step (Pendulum
0.05 s, cart-pole 0.02 s) it is split into equal sub-steps no longer than that step,
so the explicit integrators stay as stable as in the regular task.

**Surrogate reward.** The paper speaks of "surrogate rewards" without defining them.
We use the reward *rate* times the interval: the system's per-step reward, averaged
over the sub-steps of the interval, times ``dt / delta``. Its expectation per step is
the regular task's reward, and a step over a longer interval weighs more. With
``scale_reward=False`` the per-step reward is returned unscaled.

The drawn interval is returned in ``info["dt"]`` (float32, shape ``[1]``); after a
reset it is ``delta``. ``info["step_reward"]`` (float32, ``[1]``) is the per-step reward
before the scaling, whatever ``scale_reward``: an input that does not carry ``dt``
(``make_env(..., prev_reward="unscaled")``). The intervals come from their own ``numpy`` Generator, seeded
by ``reset(seed=...)``, so a seed fixes the whole sequence of intervals.
"""

from __future__ import annotations

from typing import Any, Literal, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.pendulum import PendulumEnv, angle_normalize

from .cartpole import substeps

__all__ = [
    "DT_SAMPLINGS",
    "AdvanceableEnv",
    "IntervalSampler",
    "IrregularObservationTimes",
    "IrregularPendulumEnv",
]

DTSampling = Literal["uniform", "exponential"]
#: The interval distributions :class:`IntervalSampler` knows.
DT_SAMPLINGS: tuple[str, ...] = ("uniform", "exponential")


class IntervalSampler:
    """Draws observation intervals with mean ``delta``.

    Args:
        kind: ``"uniform"`` (``U(0, 2 * delta]``) or ``"exponential"`` (mean ``delta``).
        delta: the mean interval, > 0.
        min_dt: lower clip of exponential intervals (default ``1e-3 * delta``).
        max_dt: upper clip of exponential intervals (default ``10 * delta``).
        seed: seed of the ``numpy`` Generator; :meth:`seed` re-seeds it.

    Examples:
        >>> sampler = IntervalSampler("uniform", delta=0.05, seed=0)
        >>> dts = [sampler.sample() for _ in range(1000)]
        >>> all(0.0 < dt <= 0.1 for dt in dts)
        True
        >>> abs(sum(dts) / len(dts) - 0.05) < 0.005
        True
        >>> sampler.seed(0)
        >>> sampler.sample() == dts[0]
        True
    """

    def __init__(
        self,
        kind: DTSampling,
        delta: float = 0.05,
        *,
        min_dt: float | None = None,
        max_dt: float | None = None,
        seed: int | None = None,
    ) -> None:
        if kind not in DT_SAMPLINGS:
            raise ValueError(
                f"dt_sampling={kind!r} is not supported; expected one of {DT_SAMPLINGS}."
            )
        if not (isinstance(delta, int | float) and delta > 0):
            raise ValueError(f"delta must be a positive number, got {delta!r}.")
        self.kind = kind
        self.delta = float(delta)
        self.min_dt = 1e-3 * self.delta if min_dt is None else float(min_dt)
        self.max_dt = 10.0 * self.delta if max_dt is None else float(max_dt)
        if not 0 < self.min_dt < self.max_dt:
            raise ValueError(
                f"need 0 < min_dt < max_dt, got min_dt={self.min_dt}, max_dt={self.max_dt}."
            )
        self.seed(seed)

    def seed(self, seed: int | None) -> None:
        """Re-seed the interval Generator (``None``: fresh entropy)."""
        self._rng = np.random.default_rng(seed)

    def sample(self) -> float:
        """One interval, in ``(0, 2 * delta]`` (uniform) or ``[min_dt, max_dt]``."""
        if self.kind == "uniform":
            # 1 - U[0, 1) lies in (0, 1]: the interval is never 0 and can reach 2 * delta
            return 2.0 * self.delta * (1.0 - self._rng.random())
        return float(np.clip(self._rng.exponential(self.delta), self.min_dt, self.max_dt))


@runtime_checkable
class AdvanceableEnv(Protocol):
    """An env whose physics can be run for any interval.

    ``advance(action, duration) -> (obs, reward, terminated, info)`` holds ``action``
    for ``duration`` seconds and returns the per-step reward averaged over the
    interval (unscaled).

    Examples:
        >>> from torchrl_gruode.envs import ContinuousCartPoleEnv
        >>> isinstance(IrregularPendulumEnv(), AdvanceableEnv)
        True
        >>> isinstance(ContinuousCartPoleEnv(), AdvanceableEnv)
        True
    """

    def advance(
        self, action: np.ndarray, duration: float
    ) -> tuple[np.ndarray, float, bool, dict]: ...


class IrregularPendulumEnv(PendulumEnv):
    """gymnasium's ``Pendulum-v1`` (or gym 0.18's ``Pendulum-v0``) over any interval.

    :meth:`advance` repeats the env's own semi-implicit Euler step with sub-steps of
    at most 0.05 s (the nominal step) and returns the mean per-step reward. ``step``
    is the unchanged 0.05 s step.

    Args:
        render_mode: as gymnasium's ``PendulumEnv``.
        g: gravity, as gymnasium's ``PendulumEnv``.
        dynamics: the order of one Euler step. ``"v1"`` (default, gymnasium's and gym
            >= 0.21's ``Pendulum-v1``): the new velocity is clipped to ``[-8, 8]``, then
            integrated into the angle. ``"v0"`` (gym <= 0.18's ``Pendulum-v0``, which
            pomdp-baselines' first commit and the paper's code ran): the angle integrates
            the new velocity before the clip, with the gravity term written
            ``-3 g / (2 l) sin(theta + pi)``. The two differ only while the velocity
            exceeds 8 rad/s (and in rounding).

    Examples:
        >>> import numpy as np
        >>> env = IrregularPendulumEnv()
        >>> _ = env.reset(seed=0)
        >>> env.state = np.array([0.5, 0.0])  # at rest, 0.5 rad from upright
        >>> obs, reward, terminated, info = env.advance(np.zeros(1, np.float32), 0.1)
        >>> round(float(obs[2]), 3)  # two 0.05 s sub-steps of 15 * sin(theta)
        0.731
        >>> v0 = IrregularPendulumEnv(dynamics="v0")
        >>> _ = v0.reset(seed=0)
        >>> v0.state = np.array([0.0, 7.9])  # the step takes the velocity past 8 rad/s
        >>> _ = v0.step(np.array([2.0], np.float32))
        >>> round(float(v0.state[0]), 4), float(v0.state[1])  # the angle moved 0.05 * 8.2
        (0.41, 8.0)
    """

    DYNAMICS = ("v1", "v0")

    def __init__(
        self, render_mode: str | None = None, g: float = 10.0, dynamics: str = "v1"
    ) -> None:
        if dynamics not in self.DYNAMICS:
            raise ValueError(f"dynamics must be one of {self.DYNAMICS}, got {dynamics!r}.")
        super().__init__(render_mode=render_mode, g=g)
        self.nominal_dt = self.dt
        self.dynamics = dynamics

    def step(self, u):  # noqa: D102 - gymnasium's step, or gym 0.18's order (see the class)
        if self.dynamics == "v1":
            return super().step(u)
        th, thdot = self.state
        g, m, length, dt = self.g, self.m, self.l, self.dt
        u = np.clip(u, -self.max_torque, self.max_torque)[0]
        self.last_u = u
        costs = angle_normalize(th) ** 2 + 0.1 * thdot**2 + 0.001 * (u**2)
        newthdot = thdot + (-3 * g / (2 * length) * np.sin(th + np.pi) + 3.0 / (m * length**2) * u) * dt
        newth = th + newthdot * dt
        newthdot = np.clip(newthdot, -self.max_speed, self.max_speed)
        self.state = np.array([newth, newthdot])
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), -costs, False, False, {}

    def advance(self, action: np.ndarray, duration: float) -> tuple[np.ndarray, float, bool, dict]:
        """Hold ``action`` for ``duration`` seconds; returns ``(obs, mean_reward, False, {})``."""
        n, h = substeps(duration, self.nominal_dt)
        total = 0.0
        self.dt = h
        try:
            for _ in range(n):
                obs, reward, _, _, _ = self.step(action)
                total += float(reward)
        finally:
            self.dt = self.nominal_dt
        return obs, total / n, False, {}


class IrregularObservationTimes(gym.Wrapper):
    """Observe an :class:`AdvanceableEnv` after a random interval at every step.

    Args:
        env: an env with an ``advance(action, duration)`` method
            (:class:`IrregularPendulumEnv`, :class:`~.cartpole.ContinuousCartPoleEnv`).
        sampler: draws the intervals; re-seeded by ``reset(seed=...)``.
        scale_reward: return the surrogate reward ``r * dt / delta`` (default) instead
            of the per-step reward ``r``.

    Examples:
        >>> env = IrregularObservationTimes(
        ...     IrregularPendulumEnv(), IntervalSampler("uniform", delta=0.05)
        ... )
        >>> obs, info = env.reset(seed=0)
        >>> info["dt"]
        array([0.05], dtype=float32)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> bool(0.0 < info["dt"][0] <= 0.1)
        True
        >>> bool(np.isclose(reward, info["step_reward"][0] * info["dt"][0] / 0.05))  # the surrogate
        True
    """

    def __init__(
        self, env: gym.Env, sampler: IntervalSampler, *, scale_reward: bool = True
    ) -> None:
        if not isinstance(env, AdvanceableEnv):
            raise ValueError(
                f"{type(env).__name__} has no advance(action, duration) method: irregular "
                "observation times need an env whose physics step can be set."
            )
        super().__init__(env)
        self.sampler = sampler
        self.scale_reward = scale_reward
        self._delta = np.array([sampler.delta], dtype=np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        seed = kwargs.get("seed")
        if seed is not None:
            self.sampler.seed(seed)
        obs, info = self.env.reset(**kwargs)
        info["dt"] = self._delta.copy()
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        dt = self.sampler.sample()
        obs, reward, terminated, info = self.env.advance(action, dt)
        info["step_reward"] = np.array([reward], dtype=np.float32)
        if self.scale_reward:
            reward = reward * dt / self.sampler.delta
        info["dt"] = np.array([dt], dtype=np.float32)
        return obs, float(reward), terminated, False, info
