"""The partial observation is the stated slice of the full one."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from torchrl_gruode.envs import (
    PartialObservation,
    env_info,
    list_envs,
    make_env,
    observed_indices,
)

PARTIAL = [n for n in list_envs() if not n.endswith("-F")]


def full_name(name: str) -> str:
    return (name[:-2] if name[-2:] in ("-P", "-V") else name) + "-F"


def rollout(env, actions):
    it = iter(actions)
    return env.rollout(
        len(actions), lambda td: td.set("action", next(it)), break_when_any_done=False
    )


@pytest.mark.parametrize("name", PARTIAL)
def test_partial_is_slice_of_full_on_same_trajectory(name):
    info = env_info(name)
    g = torch.Generator().manual_seed(7)
    actions = torch.rand(40, info["action_dim"], generator=g) * 2 - 1
    part_env = make_env(name, seed=11, expose_state=True)
    full_env = make_env(full_name(name), seed=11)
    part, full = rollout(part_env, actions), rollout(full_env, actions)
    part_env.close(), full_env.close()
    idx = list(info["observed_indices"])
    for key in [("observation",), ("next", "observation")]:
        # same seed, same actions: the same trajectory, seen through the mask
        assert torch.equal(part[key], full[key][..., idx])
    assert torch.equal(part["next", "state"], full["next", "observation"])
    assert torch.equal(part["next", "reward"], full["next", "reward"])
    assert full["next", "observation"].std(0).sum() > 0  # the trajectory moved


def test_pendulum_p_keeps_cos_and_sin():
    env = make_env("Pendulum-P", seed=0, expose_state=True)
    td = env.rollout(20)
    obs, state = td["next", "observation"], td["next", "state"]
    assert torch.allclose(obs.pow(2).sum(-1), torch.ones(20), atol=1e-5)  # cos^2 + sin^2
    assert torch.equal(obs, state[:, :2])
    env_v = make_env("Pendulum-V", seed=0, expose_state=True)
    td_v = env_v.rollout(5)
    assert torch.equal(td_v["observation"][:, 0], td_v["state"][:, 2])  # angular velocity


def test_cartpole_p_keeps_positions_v_velocities():
    assert observed_indices("CartPole", "P") == (0, 2)  # x, theta
    assert observed_indices("CartPole", "V") == (1, 3)  # x_dot, theta_dot


@pytest.mark.parametrize(
    ("system", "qpos_start", "nq_obs", "vel_clip"),
    # Hopper-v5 and Walker2d-v5 clip the observed velocities to [-10, 10]
    [("Hopper", 1, 5, 10), ("Walker", 1, 8, 10), ("Ant", 2, 13, None), ("HalfCheetah", 1, 8, None)],
)
def test_mujoco_split_is_qpos_vs_qvel(system, qpos_start, nq_obs, vel_clip):
    for vis in ("P", "V"):
        env = make_env(f"{system}-{vis}", seed=0)
        td = env.rollout(5, break_when_any_done=False)
        data = env.base_env.gym_env.unwrapped.data
        obs = td["next", "observation"][-1].numpy()
        qvel = data.qvel if vel_clip is None else np.clip(data.qvel, -vel_clip, vel_clip)
        expected = data.qpos[qpos_start:] if vis == "P" else qvel
        assert obs.shape == ((nq_obs,) if vis == "P" else qvel.shape)
        np.testing.assert_array_equal(obs, expected.astype(np.float32))
        env.close()


def test_meta_partial_hides_the_task():
    env = make_env("SemiCircle", seed=0, expose_state=True)
    td = env.rollout(3)
    assert td["observation"].shape[-1] == 3
    assert torch.equal(td["observation"], td["state"][:, :3])  # position and rollout flag only
    assert not torch.equal(td["state"][:, 3:], torch.zeros(3, 2))  # goal is in the state


def test_partial_observation_wrapper_validation():
    env = gym.make("Pendulum-v1")
    with pytest.raises(ValueError, match=r"indices \(5,\)"):
        PartialObservation(env, indices=(5,))
    with pytest.raises(ValueError, match="non-empty"):
        PartialObservation(env, indices=())
    with pytest.raises(ValueError, match="Unknown visibility 'X'"):
        observed_indices("Pendulum", "X")
    with pytest.raises(ValueError, match="Unknown system 'Acrobot'"):
        observed_indices("Acrobot", "P")
    wrapped = PartialObservation(env, indices=None, expose_state=True)
    obs, info = wrapped.reset(seed=0)
    assert np.array_equal(obs, info["state"]) and obs is not info["state"]
