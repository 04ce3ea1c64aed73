"""recipes/latent.py: the whole recipe on a tiny real run (the probe: tests/analysis/)."""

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


# The probe, the controls and the hidden quantities are tested in tests/analysis/test_probe.py.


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
    # the controls, on the same split: Pendulum-P observes (cos, sin), so the angle's finite
    # difference is one of them, and it knows theta_dot almost exactly (the physics, not memory)
    assert set(saved["controls"]) == {"o_t", "o_t - o_(t-1)", "[o_t, o_(t-1)]",
                                      "[o_t, a_(t-1), r_t]", "dtheta_t"}  # fmt: skip
    assert saved["controls"]["dtheta_t"]["theta_dot"] > 0.95
    data = np.load(tmp_path / "latent.npz")
    assert data["z"].shape == (4 * 200, 4)  # context_size 4, 200 steps per episode
    assert data["observation"].shape == (4 * 200, 2)  # (cos, sin)
    np.testing.assert_array_equal(data["hidden"][:, 0], data["state"][:, 2])  # theta_dot
    assert sorted(set(data["episode"].tolist())) == [0, 1, 2, 3]
    # the deterministic policy, seeded env: the same checkpoint and seed give the same numbers
    again = latent.analyse(run, episodes=4, projection="pca", out_dir=tmp_path / "again", seed=0)
    assert again["probe_r2"] == out["probe_r2"]
    assert again["episode_returns"] == out["episode_returns"]
    # the table over seeds (reproduce.sh figures): z_t, then every control, from the json
    from torchrl_gruode.analysis import latent_table

    rows = latent_table([saved, json.loads((tmp_path / "again" / "latent.json").read_text())]).splitlines()
    assert rows[0].startswith("Held-out R² of a linear (ridge) probe, mean ± std over the seeds (std with ddof=1")
    assert rows[2].endswith("| angular velocity (`theta_dot`) |")
    assert len(rows) == 4 + 1 + len(saved["controls"])
    assert rows[4] == f"| Pendulum-P | GRU-ODE | z_t | 0, 0 | 1, 1 | {saved['probe_r2']:.3f} ± 0.000 |"
    assert rows[-1].startswith("| Pendulum-P | GRU-ODE | dtheta_t | 0, 0 | 1, 1 | ")
    assert float(rows[-1].split("|")[6].split("±")[0]) > 0.95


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
    printed = capsys.readouterr().out.splitlines()
    lines = [line for line in printed if line.startswith("probe_r2")]
    controls = [line for line in printed if line.startswith("control_r2[")]
    saved = json.loads((tmp_path / "latent.json").read_text())
    assert value == saved["probe_r2"] == pytest.approx(np.mean(list(saved["r2"].values())))
    assert lines[-1] == f"probe_r2={saved['probe_r2']:.4f}"
    assert lines[:2] == [f"probe_r2[{k}]={v:.4f}" for k, v in saved["r2"].items()]
    assert saved["hidden"] == ["theta_dot", "theta"] and saved["encoder"] == "gru"
    assert len(controls) == len(saved["controls"]) == 5
    assert controls[0] == "control_r2[o_t]=" + ", ".join(
        f"{k}: {v:.4f}" for k, v in saved["controls"]["o_t"].items()
    )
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


@pytest.mark.parametrize(
    "options, message",
    [
        ({"train_fraction": 1.5}, r"train_fraction=1.5 is out of range: expected a number in \(0, 1\)"),
        ({"color_scale": "log"}, r"color_scale='log' is out of range: expected one of \['linear', 'symlog'\]"),
        ({"projection": "tsne"}, r"projection='tsne' is out of range"),
        ({"max_points": 0}, r"max_points=0 is out of range: expected an integer >= 2"),
        ({"ridge_alpha": -1}, r"ridge_alpha=-1 is out of range: expected a finite number >= 0"),
        ({"episodes": 1}, r"episodes=1 is out of range: expected an integer >= 2"),
        ({"umap": {"n_neighbors": 0}}, r"umap.n_neighbors=0 is out of range: expected an integer >= 2"),
        ({"umap": {"n_neighbours": 5}}, r"umap.n_neighbours is not an option of umap.UMAP"),
        ({"episods": 3}, r"latent.py takes no option \['episods'\]"),
    ],
)
def test_bad_options_fail_before_the_checkpoint_is_read(options, message):
    # the path does not exist: an option checked late would raise FileNotFoundError instead
    with pytest.raises(ValueError, match=message):
        latent.analyse("no/such/run", **options)


def test_a_context_key_or_quantity_the_run_lacks_is_named(tiny_runs, tmp_path):
    run = tiny_runs["runs"]["gru", 0]
    with pytest.raises(ValueError, match=r"context_key='foo' is not in the policy's rollout; it has \[.*actor_context_loc"):
        latent.analyse(run, episodes=2, context_key="foo", out_dir=str(tmp_path))
    with pytest.raises(ValueError, match="foo"):
        latent.analyse(run, episodes=2, hidden=["foo"], out_dir=str(tmp_path))
