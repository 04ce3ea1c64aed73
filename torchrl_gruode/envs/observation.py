"""Partial observability: which entries of the full observation each task keeps.

The partially observable tasks of the paper keep a subset of the full observation
vector: ``-P`` keeps the positions (angles, coordinates), ``-V`` the velocities,
``-F`` everything (the Oracle baseline). The index lists below are those of
REFERENCE.md section 2 (PyBullet tasks, from the code the paper follows) and the
qpos / qvel split of the gymnasium v5 MuJoCo observation vectors.

Pendulum-P keeps ``(cos(theta), sin(theta))``, i.e. two entries. The paper's Table 1
says ``dim(o) = 1``; the code it follows keeps both entries, and so do we.

The slicing happens on the gymnasium side (:class:`PartialObservation`), in one
``numpy`` fancy-index per step, so the TorchRL stack carries only the kept entries.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np

__all__ = ["FULL_OBS_DIMS", "OBSERVED_INDICES", "PartialObservation", "observed_indices"]

Visibility = Literal["P", "V", "F"]

#: Size of the full observation vector of each base system.
FULL_OBS_DIMS: dict[str, int] = {
    "Pendulum": 3,  # cos(theta), sin(theta), theta_dot
    "CartPole": 4,  # x, x_dot, theta, theta_dot
    "HopperBLT": 15,
    "WalkerBLT": 22,
    "AntBLT": 28,
    "HalfCheetahBLT": 26,
    "Hopper": 11,  # qpos[1:] (5) + qvel (6)
    "Walker": 17,  # qpos[1:] (8) + qvel (9)
    "Ant": 27,  # qpos[2:] (13) + qvel (14), contact forces excluded
    "HalfCheetah": 17,  # qpos[1:] (8) + qvel (9)
}


def _span(start: int, stop: int) -> tuple[int, ...]:
    return tuple(range(start, stop))


#: Kept indices of the full observation for the ``-P`` and ``-V`` variants.
OBSERVED_INDICES: dict[str, dict[str, tuple[int, ...]]] = {
    "Pendulum": {"P": (0, 1), "V": (2,)},
    "CartPole": {"P": (0, 2), "V": (1, 3)},
    "HopperBLT": {"P": (0, 1, 2, 6, 7, 8, 10, 12, 14), "V": (3, 4, 5, 9, 11, 13)},
    "WalkerBLT": {
        "P": (0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 21),
        "V": (3, 4, 5, 9, 11, 13, 15, 17, 19),
    },
    "AntBLT": {
        "P": (0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 22, 24, 25, 26, 27),
        "V": (3, 4, 5, 9, 11, 13, 15, 17, 19, 21, 23),
    },
    "HalfCheetahBLT": {
        "P": (0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 21, 22, 23, 24, 25),
        "V": (3, 4, 5, 9, 11, 13, 15, 17, 19),
    },
    "Hopper": {"P": _span(0, 5), "V": _span(5, 11)},
    "Walker": {"P": _span(0, 8), "V": _span(8, 17)},
    "Ant": {"P": _span(0, 13), "V": _span(13, 27)},
    "HalfCheetah": {"P": _span(0, 8), "V": _span(8, 17)},
}


def observed_indices(system: str, visibility: Visibility) -> tuple[int, ...]:
    """Indices of the full observation kept by ``<system>-<visibility>``.

    Args:
        system: a base system, one of the keys of :data:`OBSERVED_INDICES`
            (``"Pendulum"``, ``"HopperBLT"``, ``"Hopper"``, ...).
        visibility: ``"P"`` (positions), ``"V"`` (velocities) or ``"F"`` (all).

    Examples:
        >>> observed_indices("Pendulum", "P")
        (0, 1)
        >>> observed_indices("CartPole", "V")
        (1, 3)
        >>> observed_indices("Pendulum", "F")
        (0, 1, 2)
    """
    if system not in OBSERVED_INDICES:
        raise ValueError(f"Unknown system {system!r}; expected one of {sorted(OBSERVED_INDICES)}.")
    if visibility == "F":
        return _span(0, FULL_OBS_DIMS[system])
    if visibility not in ("P", "V"):
        raise ValueError(f"Unknown visibility {visibility!r}; expected 'P', 'V' or 'F'.")
    return OBSERVED_INDICES[system][visibility]


class PartialObservation(gym.Wrapper):
    """Keep a subset of the observation vector, as float32.

    The wrapped env's full observation is sliced with ``indices`` (``None`` keeps it
    all) and cast to ``float32``. With ``expose_state=True`` the full observation
    (also float32) is written to ``info["state"]`` at reset and at every step, so it
    can be read as a ``"state"`` key on the TorchRL side.

    Args:
        env: a gymnasium env with a 1-D ``Box`` observation space.
        indices: the entries to keep, or ``None`` for all of them.
        expose_state: also return the full observation in ``info["state"]``.

    Examples:
        >>> import gymnasium as gym
        >>> env = PartialObservation(gym.make("Pendulum-v1"), indices=(2,), expose_state=True)
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, obs.dtype, info["state"].shape
        ((1,), dtype('float32'), (3,))
        >>> bool(obs[0] == info["state"][2])
        True
    """

    def __init__(
        self,
        env: gym.Env,
        indices: Sequence[int] | None = None,
        *,
        expose_state: bool = False,
    ) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"PartialObservation needs a 1-D Box observation space, got {space}.")
        full_dim = space.shape[0]
        if indices is not None:
            indices = tuple(int(i) for i in indices)
            bad = [i for i in indices if not 0 <= i < full_dim]
            if bad or not indices:
                raise ValueError(
                    f"indices {indices} must be a non-empty list of entries in [0, {full_dim})."
                )
        self.indices = indices
        self.expose_state = expose_state
        self._index = None if indices is None else np.asarray(indices, dtype=np.intp)
        low = space.low.astype(np.float32)
        high = space.high.astype(np.float32)
        if self._index is not None:
            low, high = low[self._index], high[self._index]
        self.observation_space = gym.spaces.Box(low=low, high=high, dtype=np.float32)
        self.state_space = gym.spaces.Box(
            low=space.low.astype(np.float32), high=space.high.astype(np.float32), dtype=np.float32
        )

    def _observe(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        full = np.asarray(obs, dtype=np.float32)
        if self.expose_state:
            # a copy when nothing is sliced, so "state" and "observation" never alias
            info["state"] = full.copy() if self._index is None else full
        return full if self._index is None else full[self._index]

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return self._observe(obs, info), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._observe(obs, info), reward, terminated, truncated, info
