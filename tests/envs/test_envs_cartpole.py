"""The continuous cart-pole: classic equations, 30 N, tau 0.02, 12 deg / 2.4 m, +1 per step."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

from torchrl_gruode.envs import ContinuousCartPoleEnv, make_env
from torchrl_gruode.envs.cartpole import substeps


@pytest.mark.parametrize("action", [1.0, -1.0])
def test_full_force_matches_gymnasium_cartpole_at_30_newtons(action):
    ours, ref = ContinuousCartPoleEnv(), CartPoleEnv()
    ref.force_mag = 30.0  # gymnasium's discrete cart-pole pushes with +-force_mag
    ours.reset(seed=0)
    ref.reset(seed=0)
    ours.state = np.array([0.1, -0.2, 0.03, 0.1])
    ref.state = ours.state.copy()
    for _ in range(5):
        obs, reward, terminated, truncated, _ = ours.step(np.array([action], np.float32))
        ref_obs, ref_reward, *_ = ref.step(1 if action > 0 else 0)
        np.testing.assert_allclose(obs, ref_obs, rtol=1e-6)
        assert reward == ref_reward == 1.0 and not truncated


def test_action_scales_force_linearly_and_is_clipped():
    def x_acc(a):
        env = ContinuousCartPoleEnv()
        env.state = np.zeros(4)
        env.step(np.array([a], np.float32))
        return env.state[1] / env.tau

    assert x_acc(0.5) == pytest.approx(0.5 * x_acc(1.0))
    assert x_acc(3.0) == pytest.approx(x_acc(1.0))  # force saturates at 30 N
    assert x_acc(0.0) == 0.0


@pytest.mark.parametrize(
    ("state", "failed"),
    [
        ([2.39, 0.0, 0.0, 0.0], False),
        ([2.41, 0.0, 0.0, 0.0], True),
        ([-2.41, 0.0, 0.0, 0.0], True),
        ([0.0, 0.0, math.radians(11.9), 0.0], False),
        ([0.0, 0.0, math.radians(12.1), 0.0], True),
        ([0.0, 0.0, -math.radians(12.1), 0.0], True),
    ],
)
def test_failure_thresholds(state, failed):
    env = ContinuousCartPoleEnv(tau=1e-9)  # a step that leaves the state where it is
    env.reset(seed=0)
    env.state = np.array(state)
    _, reward, terminated, _, _ = env.step(np.zeros(1, np.float32))
    assert terminated is failed and reward == 1.0


def test_episode_limit_is_1000_steps():
    env = make_env("CartPole-F", seed=0)
    td = env.reset()
    cart = env.base_env.gym_env.unwrapped
    steps = 0
    while not td["done"].item():
        cart.state = np.zeros(4)  # keep it balanced so only the step limit can end it
        td = env.step(td.set("action", torch.zeros(1)))
        td = td["next"]
        steps += 1
    assert steps == 1000 and td["truncated"].item() and not td["terminated"].item()
    assert td["episode_reward"].item() == 1000.0


def test_random_actions_fail_early_and_reset():
    env = make_env("CartPole-P", seed=0)
    td = env.rollout(1000)
    assert 5 < td.shape[0] < 200 and td["next", "terminated"][-1].item()
    assert torch.all(td["next", "reward"] == 1.0)


def test_substeps_and_validation():
    assert substeps(0.1, 0.05) == (2, 0.05)
    assert substeps(0.05, 0.05) == (1, 0.05)
    n, h = substeps(0.0999, 0.02)
    assert n == 5 and h <= 0.02
    with pytest.raises(ValueError, match="duration must be > 0"):
        substeps(0.0, 0.02)
    with pytest.raises(ValueError, match="force_mag and tau must be > 0"):
        ContinuousCartPoleEnv(tau=0.0)
