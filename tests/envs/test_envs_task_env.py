"""TaskEnv, the TorchRL side of every task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_gruode.envs import TaskEnv, make_env, make_gym_env


def test_wraps_any_box_gymnasium_env():
    env = TaskEnv(gym.make("MountainCarContinuous-v0"), delta=1.0)
    check_env_specs(env, seed=0)
    td = env.rollout(4)
    assert td["dt"].eq(1.0).all() and td["next", "prev_action"].equal(td["action"])


def test_set_seed_makes_the_next_reset_a_seeded_reset():
    env = TaskEnv(make_gym_env("Pendulum-F"), delta=0.05)
    env.set_seed(9)
    obs = env.reset()["observation"].numpy()
    ref, _ = make_gym_env("Pendulum-F").reset(seed=9)
    np.testing.assert_array_equal(obs, ref)
    assert not np.array_equal(env.reset()["observation"].numpy(), ref)  # seed used once


def test_prev_action_is_a_copy_not_an_alias():
    env = TaskEnv(make_gym_env("Pendulum-V"), delta=0.05)
    td = env.reset()
    td = env.step(td.set("action", torch.full((1,), 0.5)))
    td["action"].fill_(-1.0)  # a collector writing in place must not change the record
    assert td["next", "prev_action"].item() == 0.5
    td["next", "reward"].fill_(123.0)
    assert td["next", "prev_reward"].item() != 123.0


def test_state_and_info_dt_are_read():
    env = TaskEnv(
        make_gym_env("CartPole-P", dt_sampling="exponential", expose_state=True),
        delta=0.05,
        dt_from_info=True,
        expose_state=True,
    )
    check_env_specs(env, seed=0)
    td = env.rollout(20, break_when_any_done=False)
    assert td["state"].shape == (20, 4) and td["observation"].shape == (20, 2)
    assert torch.equal(td["observation"], td["state"][:, [0, 2]])
    assert td["dt"][0].item() == pytest.approx(0.05)
    assert td["next", "dt"].unique().numel() == 20


def test_validation():
    with pytest.raises(ValueError, match="1-D Box action space"):
        TaskEnv(gym.make("CartPole-v1"), delta=0.02)
    with pytest.raises(ValueError, match="delta must be > 0"):
        TaskEnv(gym.make("Pendulum-v1"), delta=0.0)


# ---------------------------------------------------------------- native random actions
def test_native_random_actions_span_the_native_bounds_and_are_stored_as_drawn():
    """pomdp-baselines' random frames: uniform in Pendulum's [-2, 2] read as [-1, 1] units."""
    env = make_env("Pendulum-V", seed=0, random_actions="native")
    torch.manual_seed(0)
    td = env.rollout(400, break_when_any_done=False)  # no policy: env.rand_action
    action = td["action"]
    assert -2 <= float(action.min()) < -1.9 and 1.9 < float(action.max()) <= 2
    assert 0.4 < float((action.abs() > 1).float().mean()) < 0.6  # half of them full torque
    assert torch.equal(td["next", "prev_action"], action)  # recorded as drawn, not clipped
    assert env.action_spec.space.high.item() == 1.0  # the policy's range is unchanged


def test_a_native_random_action_acts_as_its_clipped_value():
    drawn, clipped = make_env("Pendulum-V", seed=3, random_actions="native"), make_env("Pendulum-V", seed=3)
    a, b = drawn.reset(), clipped.reset()
    for value in (1.7, -2.0, 0.4):
        a = drawn.step(a.set("action", torch.tensor([value])))["next"]
        b = clipped.step(b.set("action", torch.tensor([max(-1.0, min(1.0, value))])))["next"]
        assert torch.equal(a["observation"], b["observation"]) and torch.equal(a["reward"], b["reward"])


def test_native_random_actions_change_nothing_where_the_native_bounds_are_the_unit_box():
    env = make_env("HopperBLT-P", seed=0, random_actions="native")
    torch.manual_seed(0)
    assert float(env.rand_action(env.reset())["action"].abs().max()) <= 1


def test_random_actions_must_be_spec_or_native():
    with pytest.raises(ValueError, match=r"random_actions must be one of \('spec', 'native'\), got 'wide'"):
        make_env("Pendulum-V", random_actions="wide")
