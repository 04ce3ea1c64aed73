"""The partially observable task suite: classic control, PyBullet, MuJoCo, meta-RL.

``make_env(name, seed=..., **options)`` builds any task as a TorchRL env carrying
the keys the context encoder reads (``observation``, ``prev_action``,
``prev_reward``, ``dt``, ``is_init``); ``list_envs()`` names them and
``env_info(name)`` gives their sizes without building them. Importing this package
also registers every task as the gymnasium id ``torchrl_gruode/<name>-v0``.

Pendulum-P keeps ``(cos(theta), sin(theta))``, two entries, as the code the paper
follows does (the paper's Table 1 says one).

Examples:
    >>> from torchrl_gruode.envs import make_env, list_envs
    >>> "HopperBLT-P" in list_envs()
    True
    >>> env = make_env("CartPole-V", seed=0)
    >>> env.observation_spec["observation"].shape
    torch.Size([2])
"""

from __future__ import annotations

from .cartpole import ContinuousCartPoleEnv
from .irregular import IntervalSampler, IrregularObservationTimes, IrregularPendulumEnv
from .meta import (
    TASK_SET_SEED,
    HalfCheetahDirEnv,
    MetaTaskEnv,
    SemiCircleEnv,
    WindEnv,
    half_cheetah_dir_task_set,
    semicircle_task_set,
    wind_task_set,
)
from .observation import FULL_OBS_DIMS, OBSERVED_INDICES, PartialObservation, observed_indices
from .registry import (
    GYM_NAMESPACE,
    env_info,
    list_envs,
    make_env,
    make_gym_env,
    register_gym_envs,
    renders,
)
from .task_env import TaskEnv

register_gym_envs()

__all__ = [
    "FULL_OBS_DIMS",
    "GYM_NAMESPACE",
    "OBSERVED_INDICES",
    "TASK_SET_SEED",
    "ContinuousCartPoleEnv",
    "HalfCheetahDirEnv",
    "IntervalSampler",
    "IrregularObservationTimes",
    "IrregularPendulumEnv",
    "MetaTaskEnv",
    "PartialObservation",
    "SemiCircleEnv",
    "TaskEnv",
    "WindEnv",
    "env_info",
    "half_cheetah_dir_task_set",
    "list_envs",
    "make_env",
    "make_gym_env",
    "renders",
    "observed_indices",
    "register_gym_envs",
    "semicircle_task_set",
    "wind_task_set",
]
