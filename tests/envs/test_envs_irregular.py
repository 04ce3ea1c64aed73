"""Irregular observation times: intervals, physics over the interval, surrogate reward."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from gymnasium.envs.classic_control.pendulum import PendulumEnv
from hypothesis import given, settings
from hypothesis import strategies as st
from torchrl.envs.utils import step_mdp

from torchrl_gruode.envs import (
    ContinuousCartPoleEnv,
    IntervalSampler,
    IrregularObservationTimes,
    IrregularPendulumEnv,
    make_env,
)

IRREGULAR = ["Pendulum-P", "Pendulum-V", "Pendulum-F", "CartPole-P", "CartPole-V", "CartPole-F"]


@given(delta=st.floats(1e-3, 1.0), seed=st.integers(0, 2**31))
@settings(max_examples=25, deadline=None)
def test_uniform_intervals_lie_in_half_open_range(delta, seed):
    sampler = IntervalSampler("uniform", delta=delta, seed=seed)
    dts = np.array([sampler.sample() for _ in range(200)])
    assert (dts > 0).all() and (dts <= 2 * delta).all()


@pytest.mark.parametrize("kind", ["uniform", "exponential"])
def test_interval_means_and_reproducibility(kind):
    sampler = IntervalSampler(kind, delta=0.05, seed=0)
    dts = np.array([sampler.sample() for _ in range(20000)])
    # standard errors: 0.0002 (uniform), 0.00035 (exponential); 5 of them
    assert abs(dts.mean() - 0.05) < (0.001 if kind == "uniform" else 0.0018)
    assert dts.min() > 0
    if kind == "exponential":
        assert dts.max() <= 0.5 and dts.min() >= 0.05e-3
        assert dts.std() == pytest.approx(0.05, rel=0.05)  # exponential: std = mean
    else:
        assert dts.max() <= 0.1 and dts.std() == pytest.approx(0.1 / np.sqrt(12), rel=0.05)
    sampler.seed(0)
    assert [sampler.sample() for _ in range(5)] == dts[:5].tolist()


def test_sampler_validation():
    with pytest.raises(ValueError, match="dt_sampling='poisson'"):
        IntervalSampler("poisson")
    with pytest.raises(ValueError, match="delta must be a positive number, got 0"):
        IntervalSampler("uniform", delta=0)
    with pytest.raises(ValueError, match="min_dt < max_dt"):
        IntervalSampler("exponential", min_dt=0.2, max_dt=0.1)
    with pytest.raises(ValueError, match="no advance"):
        IrregularObservationTimes(PendulumEnv(), IntervalSampler("uniform"))


@pytest.mark.parametrize("name", IRREGULAR)
@pytest.mark.parametrize("kind", ["uniform", "exponential"])
def test_make_env_dt_key(name, kind):
    env = make_env(name, seed=0, dt_sampling=kind)
    td = env.rollout(300, break_when_any_done=False)
    dt, next_dt = td["dt"].squeeze(-1), td["next", "dt"].squeeze(-1)
    init = td["is_init"].squeeze(-1)
    assert torch.all(dt[init] == torch.tensor(0.05))  # after reset: delta
    assert torch.equal(dt[1:][~init[1:]], next_dt[:-1][~init[1:]])  # carried by step_mdp
    assert (next_dt > 0).all()
    if kind == "uniform":
        assert (next_dt <= 0.1).all()
    assert abs(next_dt.mean().item() - 0.05) < 0.01  # 300 draws: 5 standard errors
    assert next_dt.std() > 0.01  # really random
    env.close()


def test_intervals_are_reproducible_with_the_seed():
    def dts(seed, name="Pendulum-V"):
        env = make_env(name, seed=seed, dt_sampling="uniform")
        return env.rollout(50, break_when_any_done=False)["next", "dt"]

    assert torch.equal(dts(3), dts(3))
    assert not torch.equal(dts(3), dts(4))
    assert torch.equal(dts(3, "CartPole-P"), dts(3, "CartPole-F"))


def test_interval_is_the_one_simulated():
    env = make_env("Pendulum-F", seed=1, dt_sampling="uniform", scale_reward=False)
    twin = IrregularPendulumEnv()
    td = env.reset()
    for _ in range(20):
        twin.state = env.base_env.gym_env.unwrapped.state.copy()
        td = env.rand_step(td)
        torque = 2.0 * td["action"].numpy()  # actions in [-1, 1] are torques in [-2, 2]
        obs, reward, _, _ = twin.advance(torque, float(td["next", "dt"]))
        np.testing.assert_allclose(td["next", "observation"].numpy(), obs, rtol=1e-5, atol=1e-6)
        assert td["next", "reward"].item() == pytest.approx(reward, rel=1e-5)
        td = step_mdp(td)


def test_pendulum_released_from_rest_moves_further_over_longer_intervals():
    env = IrregularPendulumEnv()
    env.reset(seed=0)
    moves = []
    for duration in [0.005, 0.02, 0.05, 0.08, 0.1, 0.2, 0.5]:
        env.state = np.array([0.3, 0.0])  # at rest, 0.3 rad from upright, no torque
        env.advance(np.zeros(1, np.float32), duration)
        moves.append(abs(env.state[0] - 0.3))
    assert all(a < b for a, b in zip(moves, moves[1:])), moves
    # short interval: theta moves by about 0.5 * 15 sin(0.3) dt^2 (semi-implicit Euler: dt^2)
    env.state = np.array([0.3, 0.0])
    env.advance(np.zeros(1, np.float32), 0.01)
    assert env.state[1] == pytest.approx(15 * np.sin(0.3) * 0.01)


def test_pendulum_motion_through_make_env_grows_with_dt():
    env = make_env("Pendulum-F", seed=2, dt_sampling="uniform")
    gym_pendulum = env.base_env.gym_env.unwrapped
    dts, speeds, moves = [], [], []
    for _ in range(40):
        td = env.reset()
        gym_pendulum.state = np.array([0.3, 0.0])  # at rest, 0.3 rad from upright
        td = env.step(td.set("action", torch.zeros(1)))
        dts.append(td["next", "dt"].item())
        speeds.append(td["next", "observation"][2].item())
        moves.append(abs(gym_pendulum.state[0] - 0.3))
    dts, speeds, moves = map(np.asarray, (dts, speeds, moves))
    order = np.argsort(dts)
    assert np.all(np.diff(speeds[order]) > 0)  # about 15 sin(0.3) dt
    np.testing.assert_allclose(speeds, 15 * np.sin(0.3) * dts, rtol=0.1)
    # the angle too, within one sub-step count (gymnasium's semi-implicit Euler moves
    # theta by a dt^2 in one step but 0.75 a dt^2 in two half steps)
    for group in (dts <= 0.05, dts > 0.05):
        assert np.all(np.diff(moves[group][np.argsort(dts[group])]) > 0)
    assert moves[np.argmax(dts)] > 10 * moves[np.argmin(dts)]


def test_sub_steps_match_repeated_regular_steps():
    env, ref = IrregularPendulumEnv(), PendulumEnv()
    env.reset(seed=0)
    ref.reset(seed=0)
    u = np.array([0.7], np.float32)
    obs, reward, _, _ = env.advance(u, 0.1)  # two sub-steps of the nominal 0.05
    r1 = ref.step(u)[1]
    ref_obs, r2, *_ = ref.step(u)
    np.testing.assert_array_equal(obs, ref_obs)
    assert reward == pytest.approx((r1 + r2) / 2)  # the mean per-step reward
    ref.state = env.state.copy()
    obs, reward, _, _ = env.advance(u, 0.05)  # the nominal interval is the regular step
    ref_obs, ref_reward, *_ = ref.step(u)
    np.testing.assert_array_equal(obs, ref_obs)
    assert reward == ref_reward


@pytest.mark.parametrize("name", ["Pendulum-V", "CartPole-P"])
def test_surrogate_reward_is_rate_times_interval(name):
    kw = {"seed": 5, "dt_sampling": "uniform", "delta": 0.05}
    actions = torch.rand(60, 1, generator=torch.Generator().manual_seed(0)) * 2 - 1

    def run(scale):
        it = iter(actions)
        env = make_env(name, scale_reward=scale, **kw)
        return env.rollout(60, lambda td: td.set("action", next(it)), break_when_any_done=False)

    scaled, raw = run(True), run(False)
    assert torch.equal(scaled["next", "dt"], raw["next", "dt"])  # same intervals
    dt = raw["next", "dt"]
    torch.testing.assert_close(scaled["next", "reward"], raw["next", "reward"] * dt / 0.05)
    if name == "CartPole-P":
        assert torch.all(raw["next", "reward"] == 1.0)  # +1 per step, unscaled
    assert torch.equal(scaled["next", "prev_reward"], scaled["next", "reward"])


def test_cartpole_integrates_over_the_interval():
    env = ContinuousCartPoleEnv()
    env.reset(seed=0)
    speeds, angles = [], []
    for duration in [0.005, 0.01, 0.02, 0.05, 0.1, 0.2]:
        env.state = np.array([0.0, 0.0, 0.05, 0.0])  # pole released from rest, tilted
        env.advance(np.zeros(1), duration)
        speeds.append(env.state[3])
        angles.append(env.state[2] - 0.05)
    assert all(0 < a < b for a, b in zip(speeds, speeds[1:])), speeds
    # explicit Euler moves theta with the old speed: nothing in one step, then more
    assert angles[:3] == [0.0, 0.0, 0.0] and 0 < angles[3] < angles[4] < angles[5]
    # 0.05 s = three Euler steps of 1/60 s
    env.state = np.array([0.1, 0.2, 0.05, -0.1])
    env.advance(np.array([0.3]), 0.05)
    fine = ContinuousCartPoleEnv(tau=0.05 / 3)
    fine.state = np.array([0.1, 0.2, 0.05, -0.1])
    for _ in range(3):
        fine.step(np.array([0.3]))
    np.testing.assert_allclose(env.state, fine.state, rtol=1e-12)


def test_delta_option_changes_the_mean_interval():
    env = make_env("CartPole-V", seed=0, dt_sampling="uniform", delta=0.01)
    td = env.rollout(200, break_when_any_done=False)
    assert td["next", "dt"].max() <= 0.02 and abs(td["next", "dt"].mean() - 0.01) < 0.002
    assert td["dt"][0].item() == pytest.approx(0.01)


# ---------------------------------------------------------------- an encoder input without dt
@pytest.mark.parametrize("task", ["Pendulum-V", "CartPole-V"])
def test_the_unscaled_prev_reward_is_the_reward_before_the_surrogate_scaling(task):
    env = make_env(task, seed=0, dt_sampling="uniform", prev_reward="unscaled")
    torch.manual_seed(0)
    td = env.rollout(50, break_when_any_done=False)
    nxt = td["next"]
    # the TD target's reward stays the surrogate r * dt / delta; the encoders' input is r
    assert torch.allclose(nxt["prev_reward"] * nxt["dt"] / 0.05, nxt["reward"], rtol=1e-5, atol=1e-6)
    assert not torch.allclose(nxt["prev_reward"], nxt["reward"])
    if task == "CartPole-V":  # +1 per step however long the interval: nothing of dt is left
        assert torch.equal(nxt["prev_reward"], torch.ones_like(nxt["prev_reward"]))


def test_the_unscaled_prev_reward_needs_irregular_times():
    with pytest.raises(ValueError, match="prev_reward='unscaled' is not supported on 'Pendulum-V' without dt_sampling"):
        make_env("Pendulum-V", prev_reward="unscaled")
    with pytest.raises(ValueError, match=r"prev_reward must be one of \('reward', 'unscaled'\), got 'raw'"):
        make_env("Pendulum-V", dt_sampling="uniform", prev_reward="raw")


# --------------------------------------------------------------------------- Pendulum-v0 order
V0_REFERENCE = Path(__file__).parent / "data" / "pendulum_v0_gym018.json"


def test_v0_dynamics_match_gym_0_18_pendulum_v0():
    # recorded from gym 0.18.0's own Pendulum-v0 (the env of pomdp-baselines' first commit);
    # 12 of its 40 steps hit the 8 rad/s clip, where v0 and v1 differ
    ref = json.loads(V0_REFERENCE.read_text())
    env = IrregularPendulumEnv(dynamics="v0")
    env.reset(seed=0)
    env.state = np.array(ref["state"])
    for u, obs, reward in zip(ref["torques"], ref["observations"], ref["rewards"]):
        got, r, *_ = env.step(np.array([u], np.float32))
        np.testing.assert_allclose(got, obs, rtol=0, atol=1e-6)
        assert r == pytest.approx(reward, abs=1e-6)


def test_v1_dynamics_differ_from_v0_only_past_the_speed_limit():
    ref = json.loads(V0_REFERENCE.read_text())
    v0, v1 = IrregularPendulumEnv(dynamics="v0"), IrregularPendulumEnv()
    for env in (v0, v1):
        env.reset(seed=0)
        env.state = np.array(ref["state"])
    for u in ref["torques"][:2]:  # below 8 rad/s: the same step up to rounding
        a, b = v0.step(np.array([u], np.float32))[0], v1.step(np.array([u], np.float32))[0]
        np.testing.assert_allclose(a, b, atol=1e-9)
    v0.state, v1.state = np.array([0.0, 7.9]), np.array([0.0, 7.9])
    v0.step(np.array([2.0], np.float32))
    v1.step(np.array([2.0], np.float32))
    assert v0.state[0] == pytest.approx(0.05 * 8.2)  # the unclipped velocity moved the angle
    assert v1.state[0] == pytest.approx(0.05 * 8.0)  # the clipped one
    assert v0.state[1] == v1.state[1] == 8.0


def test_make_env_dynamics_option_reaches_the_physics():
    env = make_env("Pendulum-F", seed=4, dynamics="v0")
    assert env.base_env.gym_env.unwrapped.dynamics == "v0"
    twin = IrregularPendulumEnv(dynamics="v0")
    td = env.reset()
    for _ in range(30):
        twin.state = env.base_env.gym_env.unwrapped.state.copy()
        td = env.rand_step(td)
        obs, reward, *_ = twin.step(2.0 * td["action"].numpy())
        np.testing.assert_allclose(td["next", "observation"].numpy(), obs, rtol=1e-5, atol=1e-6)
        td = step_mdp(td)
    irregular = make_env("Pendulum-V", seed=0, dynamics="v0", dt_sampling="uniform")
    assert irregular.base_env.gym_env.unwrapped.dynamics == "v0"
    irregular.rollout(5)
    assert type(make_env("Pendulum-V").base_env.gym_env.unwrapped).__name__ == "PendulumEnv"


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("Pendulum-V", "v2", r"dynamics must be one of \('v1', 'v0'\), got 'v2'"),
        ("CartPole-V", "v0", r"dynamics='v0' is not supported on 'CartPole-V'"),
    ],
)
def test_dynamics_option_is_checked(name, value, match):
    with pytest.raises(ValueError, match=match):
        make_env(name, dynamics=value)
