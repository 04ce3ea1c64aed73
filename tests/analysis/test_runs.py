"""analysis.runs: discovery, labels, provenance and grouping on fake run folders."""

from __future__ import annotations

import json

import pytest

from torchrl_gruode.analysis import runs as R


def test_discovery_reads_curves_labels_and_commits(tmp_path):
    R.write_fake_run(tmp_path / "multirun" / "encoder=gru,seed=0", task="Pendulum-V",
                     encoder="gru", seed=0, frames=[1000, 2000], returns=[-1500.0, -700.0],
                     commit="a" * 40)  # fmt: skip
    R.write_fake_run(tmp_path / "multirun" / "x" / "seed1", task="Pendulum-V", encoder="gru",
                     seed=1, frames=[1000, 2000], returns=[-1400.0, -600.0])  # fmt: skip
    R.write_fake_run(tmp_path / "irr", task="CartPole-V", encoder="gruode", seed=0,
                     frames=[1000], returns=[50.0], use_env_dt=True, irregular=True)  # fmt: skip
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "run_info.json").write_text("{}")
    assert len(R.find_runs(tmp_path)) == 4
    with pytest.warns(UserWarning, match="no evaluation logged"):
        runs = R.load_runs(tmp_path)
    keys = sorted((r["task"], r["variant"], r["seed"], r["commit"]) for r in runs)
    assert keys == [
        ("CartPole-V-irregular", "gruode+dt", 0, "unrecorded"),
        ("Pendulum-V", "gru", 0, "a" * 40),
        ("Pendulum-V", "gru", 1, "unrecorded"),
    ]
    groups = R.group_runs(runs)
    assert [r["final_return"] for r in groups["Pendulum-V", "gru"]] == [-700.0, -600.0]
    with pytest.raises(FileNotFoundError, match="no such run"):
        R.find_runs(tmp_path / "missing")


def test_config_yaml_is_read_when_run_info_has_no_config(tmp_path):
    run = R.write_fake_run(tmp_path / "r", task="CartPole-P", encoder="lstm", seed=4,
                           frames=[10], returns=[1.0])  # fmt: skip
    (run / "run_info.json").write_text(json.dumps({"git": {"commit": "b" * 40, "dirty": True}}))
    (run / "config.yaml").write_text(
        "seed: 4\nenv:\n  name: CartPole-P\n  options: {}\nencoder:\n  name: lstm\n  inputs: oar\n"
    )
    r = R.load_run(run)
    assert (r["task"], r["variant"], r["seed"], r["commit"]) == (
        "CartPole-P", "lstm", 4, "b" * 40 + "+dirty",
    )  # fmt: skip


def test_resumed_runs_are_detected_and_keep_the_last_value(tmp_path):
    run = R.write_fake_run(tmp_path / "r", task="Pendulum-P", encoder="gru", seed=0,
                           frames=[200, 400], returns=[-5.0, -4.0])  # fmt: skip
    (run / R.RETURN_CSV).write_text("200,-5.0\n400,-4.0\n400,-3.0\n600,-2.0\n")
    r = R.load_run(run)
    assert r["resumed"] and r["frames"].tolist() == [200, 400, 600]
    assert r["returns"].tolist() == [-5.0, -3.0, -2.0]
    fresh = R.write_fake_run(tmp_path / "f", task="Pendulum-P", encoder="gru", seed=0,
                             frames=[200], returns=[-5.0])  # fmt: skip
    assert not R.load_run(fresh)["resumed"]


def test_mixed_algorithms_split_the_variants_like_the_peer_folders(tmp_path):
    for folder, enc, algo in (
        ("lstm-td3", "lstm", "td3"),
        ("gru-td3", "gru", "td3"),
        ("gruode-td3", "gruode", "td3"),
        ("gruode-sac", "gruode", "sac"),
    ):
        R.write_fake_run(
            tmp_path / "Pendulum-V" / folder / "seed0",
            task="Pendulum-V",
            encoder=enc,
            algo=algo,
            seed=0,
            frames=[1000],
            returns=[-1.0],
        )
    assert [r["variant"] for r in R.load_runs(tmp_path / "Pendulum-V" / "lstm-td3")] == [
        "lstm-td3"
    ]  # TD3 alone is named too
    runs = R.load_runs(tmp_path)
    assert {r["path"].parent.name: r["variant"] for r in runs} == {
        "lstm-td3": "lstm-td3", "gru-td3": "gru-td3", "gruode-td3": "gruode-td3",
        "gruode-sac": "gruode",  # SAC, the default, keeps the name it has in every other figure
    }  # fmt: skip
    assert R.order_variants(r["variant"] for r in runs) == [
        "gruode", "gruode-td3", "gru-td3", "lstm-td3",
    ]  # fmt: skip


def test_baselines_with_their_own_encoder_are_named_after_the_algorithm(tmp_path):
    # the meta folders of reproduce.sh: PEARL's run records encoder=gruode, which it never
    # builds (its context encoder is its own), VRM reads dt through its own models
    for folder, enc, algo, dt in (
        ("gruode", "gruode", "sac", False),
        ("pearl", "gruode", "pearl", False),
        ("varibad", "gru", "varibad", False),
        ("rl2", "gru", "rl2", False),
        ("vrm+dt", "gruode", "vrm", True),
    ):
        R.write_fake_run(tmp_path / folder / "seed0", task="SemiCircle", encoder=enc, algo=algo,
                         seed=0, frames=[1000], returns=[1.0], use_env_dt=dt)  # fmt: skip
    runs = R.load_runs(tmp_path)
    assert {r["path"].parent.name: r["variant"] for r in runs} == {
        "gruode": "gruode",
        "pearl": "pearl",
        "varibad": "gru-varibad",
        "rl2": "gru-rl2",
        "vrm+dt": "vrm+dt",
    }
    # an algorithm this library does not register keeps the encoder's name
    R.write_fake_run(tmp_path / "other" / "seed0", task="SemiCircle", encoder="gru",
                     algo="not-registered", seed=0, frames=[1000], returns=[1.0])  # fmt: skip
    assert [r["variant"] for r in R.load_runs(tmp_path / "other")] == ["gru-not-registered"]


def test_label_and_order_rules():
    enc = {"name": "gru", "inputs": "oar", "use_env_dt": False}
    assert R.variant_label({"encoder": enc}) == "gru"
    assert R.variant_label({"encoder": {**enc, "use_env_dt": True}}) == "gru+dt"
    assert R.variant_label({"encoder": {**enc, "inputs": "oard"}}) == "gru+dt"
    assert R.variant_label({"encoder": enc, "x": {"y": 3}}, ["x.y"]) == "gru x.y=3"
    assert R.task_label({"env": {"name": "CartPole-V", "options": {"dt_sampling": None}}}) == (
        "CartPole-V"
    )
    assert R.order_variants(["mlp", "gru+dt", "gruode+dt", "gru"]) == [
        "gruode+dt", "gru", "gru+dt", "mlp",
    ]  # fmt: skip
    # the paper's Table 1 order, irregular tasks after their regular one
    assert R.order_tasks(["CartPole-V", "Pendulum-V", "CartPole-P", "Pendulum-P",
                          "CartPole-V-irregular"]) == [
        "Pendulum-P", "Pendulum-V", "CartPole-P", "CartPole-V", "CartPole-V-irregular",
    ]  # fmt: skip


def test_duplicate_seeds_warn_and_selection_names_what_exists():
    runs = [{"task": "T", "variant": "gru", "seed": 0, "final_frames": 10} for _ in range(2)]
    with pytest.warns(UserWarning, match="repeat"):
        R.group_runs(runs)
    with pytest.raises(ValueError, match=r"variants=\['mlp'\]; the runs have variants \['gru'\]"):
        R.select_runs(runs, variants=["mlp"])
    with pytest.raises(ValueError, match="same length"):
        R.write_fake_run("unused", task="T", encoder="gru", seed=0, frames=[1], returns=[])
