"""analysis.probe: ridge and R² against scikit-learn, the episode split, the controls."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

# the module, not the function torchrl_gruode.analysis re-exports under the same name
P = importlib.import_module("torchrl_gruode.analysis.probe")


def synthetic(n_episodes=10, steps=60, dim=6, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(n_episodes * steps, dim)) * rng.uniform(0.1, 10.0, size=dim)
    weight = rng.normal(size=(dim, 2))
    y = z @ weight + np.array([3.0, -1.0]) + noise * rng.normal(size=(len(z), 2))
    return z, y, np.repeat(np.arange(n_episodes), steps)


def test_ridge_and_r2_match_scikit_learn():
    from sklearn.linear_model import Ridge
    from sklearn.metrics import r2_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    z, y, _ = synthetic(noise=2.0)
    for alpha in (0.0, 1.0, 100.0):
        ours = P.ridge_predict(P.ridge_fit(z, y, alpha), z)
        ref = make_pipeline(StandardScaler(), Ridge(alpha=alpha)).fit(z, y).predict(z)
        np.testing.assert_allclose(ours, ref, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(P.r2_score(y, ours), r2_score(y, ref, multioutput="raw_values"))
    with pytest.raises(ValueError, match="alpha must be >= 0"):
        P.ridge_fit(z, y, -1.0)


def test_probe_splits_by_episode_and_recovers_a_linear_relation():
    z, y, episode = synthetic(noise=0.01)
    out = P.probe(z, y, episode, alpha=1e-3, seed=0)
    assert len(out["r2"]) == 2 and all(r > 0.999 for r in out["r2"])
    assert len(out["train_episodes"]) == 7 and len(out["test_episodes"]) == 3
    assert not set(out["train_episodes"]) & set(out["test_episodes"])
    np.testing.assert_array_equal(out["test_mask"], np.isin(episode, out["test_episodes"]))
    unrelated = P.probe(z, np.random.default_rng(2).normal(size=len(z)), episode, seed=0)
    assert abs(unrelated["r2"][0]) < 0.1


def test_controls_of_a_pendulum_observing_its_angle():
    # a pendulum swinging freely: theta(t) = sin(t + phase) * 2, observed as (cos, sin)
    dt, steps = 0.05, 200
    t = np.arange(steps) * dt
    thetas, episode = [], []
    for i, phase in enumerate(np.linspace(0, 3, 8)):
        thetas.append(2.0 * np.sin(2.0 * t + phase))
        episode.append(np.full(steps, i))
    theta, episode = np.concatenate(thetas), np.concatenate(episode)
    theta_dot = np.concatenate([4.0 * np.cos(2.0 * t + p) for p in np.linspace(0, 3, 8)])
    obs = np.stack([np.cos(theta), np.sin(theta)], -1)
    prev_action, reward = np.zeros((len(obs), 1)), -(theta**2)[:, None]
    feats = P.control_features(obs, episode, task="Pendulum-P", previous_action=prev_action,
                               reward=reward)  # fmt: skip
    assert sorted(feats) == sorted(["o_t", "o_t - o_(t-1)", "[o_t, o_(t-1)]",
                                    "[o_t, a_(t-1), r_t]", "dtheta_t"])  # fmt: skip
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    assert (feats["o_t - o_(t-1)"][starts] == 0).all()  # no difference across episodes
    np.testing.assert_allclose(feats["[o_t, o_(t-1)]"][1:3, 2:], obs[0:2])
    r2 = P.probe_features(feats, theta_dot, episode, alpha=1e-6)
    assert r2["dtheta_t"][0] > 0.98  # a finite difference of the angle knows the velocity
    assert r2["o_t"][0] < r2["dtheta_t"][0]
    assert P.control_features(obs, episode).keys() == {"o_t", "o_t - o_(t-1)", "[o_t, o_(t-1)]"}


def test_hidden_quantities_of_the_classic_tasks():
    assert P.hidden_names("Pendulum-P") == ["theta_dot"]
    assert P.hidden_names("Pendulum-V") == ["theta"]
    assert P.hidden_names("CartPole-P") == ["x_dot"]
    assert P.hidden_names("CartPole-V") == ["x"]
    assert P.hidden_names("CartPole-V", ["theta", 0]) == ["theta", "x"]
    with pytest.raises(ValueError, match="unknown hidden quantity"):
        P.hidden_names("CartPole-P", "omega")
    with pytest.raises(ValueError, match="out of range"):
        P.hidden_names("CartPole-P", 7)
    theta = np.array([0.3, -2.9, 3.1])
    states = np.stack([np.cos(theta), np.sin(theta), np.ones(3)], -1)
    np.testing.assert_allclose(P.hidden_values(states, "Pendulum-V", ["theta"])[:, 0], theta)


def test_theta_from_start_unwraps_the_angle_of_each_episode():
    # the paper's Fig. 3b colours by the angle difference from the initial position: a
    # pendulum spinning through +-pi keeps a growing value, and each episode starts at 0
    t = np.arange(100) * 0.1
    theta = np.concatenate([1.0 + 0.5 * t, -2.0 - 0.3 * t])  # two episodes, both cross pi
    episode = np.repeat([0, 1], 100)
    wrapped = np.arctan2(np.sin(theta), np.cos(theta))
    states = np.stack([np.cos(wrapped), np.sin(wrapped), np.zeros_like(wrapped)], -1)
    out = P.hidden_values(states, "Pendulum-P", ["theta_from_start", "theta"], episode=episode)
    np.testing.assert_allclose(out[:100, 0], 0.5 * t, atol=1e-9)
    np.testing.assert_allclose(out[100:, 0], -0.3 * t, atol=1e-9)
    np.testing.assert_allclose(out[:, 1], wrapped)
    assert P.hidden_names("Pendulum-P", ["theta_dot", "theta_from_start"]) == ["theta_dot", "theta_from_start"]
    with pytest.raises(ValueError, match="theta_from_start needs the episode of each row"):
        P.hidden_values(states, "Pendulum-P", ["theta_from_start"])
    with pytest.raises(ValueError, match="unknown hidden quantity 'theta_from_start' for CartPole-P"):
        P.hidden_names("CartPole-P", ["theta_from_start"])
