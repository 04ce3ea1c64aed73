"""Names, sizes, options and gymnasium registration of the task suite."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from torchrl_gruode.envs import env_info, list_envs, make_env, make_gym_env

# name: (obs_dim, action_dim, max_steps, family), written from REFERENCE.md section 2
# (Pendulum-P keeps (cos, sin): 2 entries, as the code the paper follows does).
EXPECTED = {
    "Pendulum-P": (2, 1, 200, "classic"),
    "Pendulum-V": (1, 1, 200, "classic"),
    "Pendulum-F": (3, 1, 200, "classic"),
    "CartPole-P": (2, 1, 1000, "classic"),
    "CartPole-V": (2, 1, 1000, "classic"),
    "CartPole-F": (4, 1, 1000, "classic"),
    "HopperBLT-P": (9, 3, 1000, "pybullet"),
    "HopperBLT-V": (6, 3, 1000, "pybullet"),
    "HopperBLT-F": (15, 3, 1000, "pybullet"),
    "WalkerBLT-P": (13, 6, 1000, "pybullet"),
    "WalkerBLT-V": (9, 6, 1000, "pybullet"),
    "WalkerBLT-F": (22, 6, 1000, "pybullet"),
    "AntBLT-P": (17, 8, 1000, "pybullet"),
    "AntBLT-V": (11, 8, 1000, "pybullet"),
    "AntBLT-F": (28, 8, 1000, "pybullet"),
    "HalfCheetahBLT-P": (17, 6, 1000, "pybullet"),
    "HalfCheetahBLT-V": (9, 6, 1000, "pybullet"),
    "HalfCheetahBLT-F": (26, 6, 1000, "pybullet"),
    "Hopper-P": (5, 3, 1000, "mujoco"),
    "Hopper-V": (6, 3, 1000, "mujoco"),
    "Hopper-F": (11, 3, 1000, "mujoco"),
    "Walker-P": (8, 6, 1000, "mujoco"),
    "Walker-V": (9, 6, 1000, "mujoco"),
    "Walker-F": (17, 6, 1000, "mujoco"),
    "Ant-P": (13, 8, 1000, "mujoco"),
    "Ant-V": (14, 8, 1000, "mujoco"),
    "Ant-F": (27, 8, 1000, "mujoco"),
    "HalfCheetah-P": (8, 6, 1000, "mujoco"),
    "HalfCheetah-V": (9, 6, 1000, "mujoco"),
    "HalfCheetah-F": (17, 6, 1000, "mujoco"),
    "SemiCircle": (3, 2, 120, "meta"),  # (x, y) and the rollout flag (pomdp-baselines' done_mdp)
    "SemiCircle-F": (5, 2, 120, "meta"),
    "Wind": (2, 2, 75, "meta"),
    "Wind-F": (4, 2, 75, "meta"),
    "HalfCheetahDir": (21, 6, 400, "meta"),  # 17, torso (x, y, z) as pomdp-baselines', the flag
    "HalfCheetahDir-F": (22, 6, 400, "meta"),
}

# REFERENCE.md section 2, verbatim.
BLT_INDICES = {
    "HopperBLT-P": [0, 1, 2, 6, 7, 8, 10, 12, 14],
    "HopperBLT-V": [3, 4, 5, 9, 11, 13],
    "WalkerBLT-P": [0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 21],
    "WalkerBLT-V": [3, 4, 5, 9, 11, 13, 15, 17, 19],
    "AntBLT-P": [0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 22, 24, 25, 26, 27],
    "AntBLT-V": [3, 4, 5, 9, 11, 13, 15, 17, 19, 21, 23],
    "HalfCheetahBLT-P": [0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 21, 22, 23, 24, 25],
    "HalfCheetahBLT-V": [3, 4, 5, 9, 11, 13, 15, 17, 19],
}


def test_list_envs_is_the_contract():
    assert list_envs() == list(EXPECTED)
    assert all(isinstance(n, str) for n in list_envs())
    for family in ("classic", "pybullet", "mujoco", "meta"):
        assert list_envs(family) == [n for n, v in EXPECTED.items() if v[3] == family]


@pytest.mark.parametrize("name", list(EXPECTED))
def test_env_info_matches_reference(name):
    obs_dim, action_dim, max_steps, family = EXPECTED[name]
    info = env_info(name)
    assert (info["obs_dim"], info["action_dim"], info["max_steps"], info["family"]) == (
        obs_dim,
        action_dim,
        max_steps,
        family,
    )
    assert len(info["observed_indices"]) == obs_dim
    assert info["delta"] > 0


@pytest.mark.parametrize("name", list(BLT_INDICES))
def test_pybullet_indices_are_reference_lists(name):
    assert list(env_info(name)["observed_indices"]) == BLT_INDICES[name]


@pytest.mark.parametrize("name", list(EXPECTED))
def test_built_env_sizes_match_info(name):
    info = env_info(name)
    env = make_env(name, seed=0, expose_state=True)
    try:
        assert env.batch_size == torch.Size([])
        assert env.observation_spec["observation"].shape == (info["obs_dim"],)
        assert env.observation_spec["state"].shape == (info["state_dim"],)
        assert env.action_spec.shape == (info["action_dim"],)
        low, high = env.action_spec.space.low, env.action_spec.space.high
        assert torch.equal(low, -torch.ones(info["action_dim"]))
        assert torch.equal(high, torch.ones(info["action_dim"]))
        assert env.transform[1].max_steps == info["max_steps"]
    finally:
        env.close()


def test_nominal_delta_is_the_physics_step():
    assert env_info("Pendulum-V")["delta"] == 0.05
    assert env_info("CartPole-P")["delta"] == 0.02
    for name, attr in [("HopperBLT-P", None), ("Hopper-P", "dt"), ("Ant-V", "dt")]:
        env = make_env(name, seed=0)
        env.reset()
        unwrapped = env.base_env.gym_env.unwrapped
        physics_dt = unwrapped.scene.dt if attr is None else getattr(unwrapped, attr)
        assert env_info(name)["delta"] == pytest.approx(physics_dt)
        env.close()


def test_unknown_name_lists_names_and_closest_match():
    with pytest.raises(ValueError, match=r"Did you mean 'HopperBLT-P'\?") as err:
        make_env("HoperBLT-P")
    assert "Pendulum-V" in str(err.value) and "SemiCircle-F" in str(err.value)
    with pytest.raises(ValueError, match="Unknown env name"):
        env_info("Pendulum")
    with pytest.raises(ValueError, match="Unknown env name"):
        make_gym_env("nothing-like-it")


@pytest.mark.parametrize(
    ("name", "options", "match"),
    [
        ("Pendulum-V", {"frame_stak": 3}, "Did you mean 'frame_stack'"),
        ("Pendulum-V", {"frame_stack": 0}, "frame_stack must be an int >= 1"),
        ("Pendulum-V", {"frame_stack": 2.5}, "frame_stack"),
        ("Pendulum-V", {"expose_state": "yes"}, "expose_state must be a bool"),
        ("Pendulum-V", {"dt_sampling": "gaussian"}, "dt_sampling='gaussian'"),
        ("Pendulum-V", {"dt_sampling": "uniform", "delta": -0.1}, "delta must be a positive"),
        ("Pendulum-V", {"delta": 0.1}, "only applies with dt_sampling"),
        ("Pendulum-V", {"scale_reward": False}, "only applies with dt_sampling"),
        ("HopperBLT-P", {"dt_sampling": "uniform"}, "not supported on 'HopperBLT-P'"),
        ("Hopper-V", {"dt_sampling": "exponential"}, "not supported on 'Hopper-V'"),
        ("SemiCircle", {"dt_sampling": "uniform"}, "not supported on 'SemiCircle'"),
        ("Pendulum-V", {"task_set": "eval"}, "not a meta-RL task"),
        ("CartPole-F", {"task_index": 0}, "not a meta-RL task"),
        ("SemiCircle", {"task_set": "test"}, "task_set='test'"),
        ("SemiCircle", {"task_index": 80}, r"task_index=80 is out of range.*\[0, 80\)"),
        ("Wind", {"task_set": "eval", "task_index": 20}, r"\[0, 20\)"),
        ("SemiCircle", {"task_index": "3"}, "task_index='3'"),
    ],
)
def test_bad_options_raise(name, options, match):
    with pytest.raises(ValueError, match=match):
        make_env(name, **options)


def test_default_valued_options_are_accepted_everywhere():
    # a config may pass every option with its default; that must work on any task
    env = make_env(
        "HopperBLT-P",
        dt_sampling=None,
        delta=0.05,
        scale_reward=True,
        task_set="train",
        task_index=None,
        frame_stack=1,
        expose_state=False,
    )
    assert "state" not in env.observation_spec.keys()
    env.close()


def test_device_and_seed_arguments():
    env = make_env("CartPole-V", seed=3, device="cpu")
    assert env.device == torch.device("cpu")
    a = env.reset()["observation"]
    b = make_env("CartPole-V", seed=3).reset()["observation"]
    c = make_env("CartPole-V", seed=4).reset()["observation"]
    assert torch.equal(a, b) and not torch.equal(a, c)


@pytest.mark.parametrize("name", list(EXPECTED))
def test_gymnasium_ids_are_registered(name):
    spec = gym.spec(f"torchrl_gruode/{name}-v0")
    assert spec.max_episode_steps == EXPECTED[name][2]


@pytest.mark.parametrize("name", ["Pendulum-V", "CartPole-P", "SemiCircle", "HalfCheetahDir-F"])
def test_gymnasium_make_gives_partial_obs_and_unit_actions(name):
    obs_dim, action_dim, max_steps, _ = EXPECTED[name]
    env = gym.make(f"torchrl_gruode/{name}-v0")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (obs_dim,) and obs.dtype == np.float32
    assert env.action_space.shape == (action_dim,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    env.close()
    with warnings.catch_warnings():  # "wrapped env" and "infinite bounds" notices
        warnings.simplefilter("ignore")
        check_env(make_gym_env(name), skip_render_check=True)  # includes seeded-reset checks


def test_gymnasium_time_limit_and_options():
    env = gym.make("torchrl_gruode/Pendulum-P-v0", dt_sampling="uniform")
    _, info = env.reset(seed=0)
    assert info["dt"][0] == np.float32(0.05)
    steps, truncated = 0, False
    while not truncated:
        _, _, _, truncated, info = env.step(env.action_space.sample())
        assert 0 < info["dt"][0] <= 0.1
        steps += 1
    assert steps == 200


def test_render_mode_gives_frames_where_the_task_renders():
    env = make_env("Pendulum-V", seed=0, render_mode="rgb_array")
    env.reset()
    frame = env.base_env.gym_env.render()
    assert frame.ndim == 3 and frame.shape[-1] == 3 and frame.std() > 0
    with pytest.raises(ValueError, match="render_mode='rgb_array' is not supported on 'CartPole-V'"):
        make_env("CartPole-V", render_mode="rgb_array")
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array', got 'human'"):
        make_env("Pendulum-V", render_mode="human")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"seed": -1}, r"seed must be None or an int >= 0, got seed=-1"),
        ({"seed": 1.5}, r"seed must be None or an int >= 0, got seed=1.5"),
        ({"device": "foo"}, r"device='foo' is not a device torch knows"),
    ],
)
def test_make_env_checks_seed_and_device_first(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_env("Pendulum-V", **kwargs)
