"""recipes/latent.py: the probe against closed cases, then the whole recipe on a tiny real run."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

ROOT = Path(__file__).resolve().parents[2]


def load_recipe(name: str):
    path = ROOT / "recipes" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"recipe_{name}_under_test", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


latent = load_recipe("latent")
FAST_UMAP = {"n_neighbors": 5, "n_epochs": 50, "compatibility_layout": True}


# --------------------------------------------------------------------------- closed cases
def synthetic(n_episodes=10, steps=60, dim=6, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(n_episodes * steps, dim)) * rng.uniform(0.1, 10.0, size=dim)
    weight = rng.normal(size=(dim, 2))
    y = z @ weight + np.array([3.0, -1.0]) + noise * rng.normal(size=(len(z), 2))
    return z, y, np.repeat(np.arange(n_episodes), steps)


def test_probe_recovers_a_known_linear_relation():
    z, y, episode = synthetic(noise=0.01)
    out = latent.probe(z, y, episode, alpha=1e-3, seed=0)
    assert len(out["r2"]) == 2 and all(r > 0.999 for r in out["r2"])
    assert len(out["train_episodes"]) == 7 and len(out["test_episodes"]) == 3
    assert not set(out["train_episodes"]) & set(out["test_episodes"])
    held_out = np.isin(episode, out["test_episodes"])
    np.testing.assert_array_equal(out["test_mask"], held_out)  # split by episode, not by step


def test_probe_of_an_unrelated_target_scores_about_zero():
    z, _, episode = synthetic(seed=1)
    y = np.random.default_rng(2).normal(size=len(z))
    out = latent.probe(z, y, episode, alpha=1.0, seed=0)
    assert abs(out["r2"][0]) < 0.1


def test_ridge_and_r2_match_scikit_learn():
    sklearn = pytest.importorskip("sklearn")
    from sklearn.linear_model import Ridge
    from sklearn.metrics import r2_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    assert sklearn.__version__
    z, y, _ = synthetic(noise=2.0)
    for alpha in (0.0, 1.0, 100.0):
        ours = latent.ridge_predict(latent.ridge_fit(z, y, alpha), z)
        ref = make_pipeline(StandardScaler(), Ridge(alpha=alpha)).fit(z, y).predict(z)
        np.testing.assert_allclose(ours, ref, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(
            latent.r2_score(y, ours), r2_score(y, ref, multioutput="raw_values")
        )


def test_hidden_quantities_of_the_classic_tasks():
    assert latent.hidden_names("Pendulum-P") == ["theta_dot"]
    assert latent.hidden_names("Pendulum-V") == ["theta"]
    assert latent.hidden_names("CartPole-P") == ["x_dot"]
    assert latent.hidden_names("CartPole-V") == ["x"]
    assert latent.hidden_names("CartPole-V", ["theta", 0]) == ["theta", "x"]
    with pytest.raises(ValueError, match="unknown hidden quantity"):
        latent.hidden_names("CartPole-P", "omega")
    theta = np.array([0.3, -2.9, 3.1])
    states = np.stack([np.cos(theta), np.sin(theta), np.ones(3)], -1)
    np.testing.assert_allclose(latent.hidden_values(states, "Pendulum-V", ["theta"])[:, 0], theta)


# --------------------------------------------------------------------------- the recipe
def test_recipe_on_a_tiny_run(tiny_runs, tmp_path):
    run = tiny_runs["runs"]["gruode", 0]
    out = latent.analyse(run, episodes=4, umap=FAST_UMAP, out_dir=tmp_path, seed=0)
    for name in ("latent.png", "latent.pdf", "latent.json", "latent.npz"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "latent.png").read_bytes()[:4] == b"\x89PNG"
    saved = json.loads((tmp_path / "latent.json").read_text())
    assert math.isfinite(saved["probe_r2"]) and saved["probe_r2"] == out["probe_r2"]
    assert saved["r2"] == {"theta_dot": saved["probe_r2"]} and saved["hidden"] == ["theta_dot"]
    assert saved["frames"] == 400 and saved["task"] == "Pendulum-P" and saved["encoder"] == "gruode"
    assert len(saved["train_episodes"]) == 3 and len(saved["test_episodes"]) == 1
    data = np.load(tmp_path / "latent.npz")
    assert data["z"].shape == (4 * 200, 4)  # context_size 4, 200 steps per episode
    np.testing.assert_array_equal(data["hidden"][:, 0], data["state"][:, 2])  # theta_dot
    assert sorted(set(data["episode"].tolist())) == [0, 1, 2, 3]
    # the deterministic policy, seeded env: the same checkpoint and seed give the same numbers
    again = latent.analyse(run, episodes=4, projection="pca", out_dir=tmp_path / "again", seed=0)
    assert again["probe_r2"] == out["probe_r2"]
    assert again["episode_returns"] == out["episode_returns"]


def test_recipe_config_prints_the_probe_r2(tiny_runs, tmp_path, capsys):
    # the command line's config, composed in-process (a subprocess would import torch again)
    run = tiny_runs["runs"]["gru", 1]
    ckpt = (run / "checkpoints" / (run / "checkpoints" / "latest").read_text().strip()).resolve()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("latent", overrides=[
            f'ckpt_path="{ckpt}"', "episodes=3", "projection=pca", "hidden=[theta_dot,theta]",
            f"out_dir={tmp_path}",
        ])  # fmt: skip
    value = latent.run(cfg)
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("probe_r2")]
    saved = json.loads((tmp_path / "latent.json").read_text())
    assert value == saved["probe_r2"] == pytest.approx(np.mean(list(saved["r2"].values())))
    assert lines[-1] == f"probe_r2={saved['probe_r2']:.4f}"
    assert lines[:2] == [f"probe_r2[{k}]={v:.4f}" for k, v in saved["r2"].items()]
    assert saved["hidden"] == ["theta_dot", "theta"] and saved["encoder"] == "gru"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "latent.json", "latent.npz", "latent.pdf", "latent.png",
    ]  # fmt: skip


def test_checkpoint_paths_resolve_to_the_same_state(tiny_runs):
    from torchrl_gruode.training.restore import find_checkpoint

    state = find_checkpoint(tiny_runs["runs"]["gru", 0])
    assert state.name == "state.pt" and state.parent.parent.name == "checkpoints"
    assert state.parent.parent.parent == tiny_runs["runs"]["gru", 0]
    assert find_checkpoint(state) == state
    assert find_checkpoint(state.parent) == state
    assert find_checkpoint(state.parent.parent) == state
