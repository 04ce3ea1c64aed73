"""recipes/plot.py on tiny real runs: curves, bars, and a final-return table that is right."""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
ENCODERS, SEEDS = ("gruode", "gru"), (0, 1)  # what the tiny_runs fixture (conftest.py) made


def load_recipe(name: str):
    spec = importlib.util.spec_from_file_location(
        f"recipe_{name}_under_test", ROOT / "recipes" / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


plot = load_recipe("plot")


def final_mean_std(summaries, encoder):
    values = np.array([summaries[encoder, s]["final_eval"]["mean"] for s in SEEDS])
    return values.mean(), values.std()


def test_curves_and_table_match_the_runs_summaries(tiny_runs, tmp_path):
    out = plot.make_plots(tiny_runs["root"], tmp_path, mode="curves")
    assert out["runs"] == len(ENCODERS) * len(SEEDS)
    for name in ("curves.png", "curves.pdf", "results.md", "results.csv"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "curves.png").read_bytes()[:4] == b"\x89PNG"

    lines = out["table"].splitlines()
    assert lines[0] == "| Task | gruode | gru |"  # paper order, Table 6 layout
    assert len(lines) == 3 and lines[2].startswith("| Pendulum-P | ")
    cells = [c.strip().strip("*") for c in lines[2].strip("|").split("|")[1:]]
    rows = {r["label"]: r for r in csv.DictReader(open(tmp_path / "results.csv"))}
    for encoder, cell in zip(ENCODERS, cells):
        mean, std = final_mean_std(tiny_runs["summaries"], encoder)
        assert cell == f"{mean:.1f} ± {std:.1f}"
        assert float(rows[encoder]["mean"]) == pytest.approx(mean, rel=1e-9)
        assert float(rows[encoder]["std"]) == pytest.approx(std, rel=1e-9, abs=1e-9)
        assert rows[encoder]["n"] == str(len(SEEDS)) and rows[encoder]["task"] == "Pendulum-P"
    assert (tmp_path / "results.md").read_text().startswith(out["table"])


def test_mean_curve_is_the_mean_over_seeds_of_the_csv_logs(tiny_runs):
    runs = [plot.load_run(tiny_runs["runs"]["gru", s]) for s in SEEDS]
    frames, mean, std = plot.mean_curve(runs)
    history = [tiny_runs["summaries"]["gru", s]["history"]["eval"] for s in SEEDS]
    assert frames.tolist() == [h["frames"] for h in history[0]] == [200, 400]
    per_seed = np.array([[h["mean"] for h in hist] for hist in history])
    np.testing.assert_allclose(mean, per_seed.mean(0))
    np.testing.assert_allclose(std, per_seed.std(0))


def test_bars_group_variants_by_their_config_not_their_folder(tiny_runs, tmp_path):
    # A copy of a gru run that "read dt on an irregular task": only run_info.json says so.
    src = tiny_runs["runs"]["gru", 0]
    fake = tmp_path / "runs" / "any-name"
    shutil.copytree(src / "logs", fake / "logs")
    info = json.loads((src / "run_info.json").read_text())
    info["config"]["encoder"]["use_env_dt"] = True
    info["config"]["env"]["options"] = {"dt_sampling": "uniform", "delta": 0.05}
    (fake / "run_info.json").write_text(json.dumps(info))

    out = plot.make_plots([tiny_runs["sweep"], fake.parent], tmp_path / "bars", mode="bars")
    assert (tmp_path / "bars" / "bars.png").stat().st_size > 0
    assert (tmp_path / "bars" / "bars.pdf").stat().st_size > 0
    assert set(out["final"]) == {
        ("Pendulum-P", "gruode"), ("Pendulum-P", "gru"), ("Pendulum-P-irregular", "gru+dt"),
    }  # fmt: skip
    lines = out["table"].splitlines()
    assert lines[0] == "| Task | gruode | gru | gru+dt |"
    assert lines[2].startswith("| Pendulum-P | ") and lines[2].endswith(" | - |")
    assert lines[3].startswith("| Pendulum-P-irregular | - | - | ")
    assert "(n=1)" in lines[3]  # seed counts differ between cells, so each cell shows its own
    only = plot.make_plots(fake.parent, tmp_path / "one", mode="bars", labels=["gru+dt"])
    assert only["final"]["Pendulum-P-irregular", "gru+dt"]["values"] == [
        tiny_runs["summaries"]["gru", 0]["final_eval"]["mean"]
    ]


def test_label_rules():
    enc = {"name": "gru", "inputs": "oar", "use_env_dt": False}
    assert plot.variant_label({"encoder": enc}) == "gru"
    assert plot.variant_label({"encoder": {**enc, "use_env_dt": True}}) == "gru+dt"
    assert plot.variant_label({"encoder": {**enc, "inputs": "oard"}}) == "gru+dt"
    assert plot.task_label({"env": {"name": "CartPole-V", "options": {"dt_sampling": None}}}) == (
        "CartPole-V"
    )
    assert plot.order_labels(["mlp", "gru+dt", "gruode+dt", "gru"]) == [
        "gruode+dt", "gru", "gru+dt", "mlp",
    ]  # fmt: skip


def test_resumed_run_logs_keep_the_last_value_of_a_step(tmp_path):
    path = tmp_path / "return.csv"
    path.write_text("200,-5.0\n400,-4.0\n400,-3.0\n600,-2.0\n")
    steps, values = plot.read_scalar_csv(path)
    assert steps.tolist() == [200, 400, 600] and values.tolist() == [-5.0, -3.0, -2.0]


def test_command_line_writes_only_its_outputs(tiny_runs, tmp_path):
    work = tmp_path / "cwd"
    work.mkdir()
    out = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "plot.py"), f"runs={tiny_runs['sweep']}",
         "out_dir=figs", "mode=bars", "name=final", "precision=2"],
        cwd=work, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[0] == "| Task | gruode | gru |"
    mean, std = final_mean_std(tiny_runs["summaries"], "gruode")
    assert f"{mean:.2f} ± {std:.2f}" in out.stdout
    assert sorted(p.name for p in work.iterdir()) == ["figs"]  # no Hydra folders or logs
    names = sorted(p.name for p in (work / "figs").iterdir())
    assert names == ["final.pdf", "final.png", "results.csv", "results.md"]


def test_no_runs_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no run with an evaluation"):
        plot.make_plots(tmp_path, tmp_path / "out")
    with pytest.raises(FileNotFoundError, match="no such run"):
        plot.find_runs(tmp_path / "missing")


def test_fixture_made_what_these_tests_assume(tiny_runs):
    assert tiny_runs["encoders"] == ENCODERS and tiny_runs["seeds"] == SEEDS
