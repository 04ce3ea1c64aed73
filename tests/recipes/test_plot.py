"""recipes/plot.py on tiny real runs and on fake run folders: figures, tables, peer mode."""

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
import yaml
from hydra import compose, initialize_config_dir

from torchrl_gruode.analysis import write_fake_run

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


def config(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose("plot", overrides=list(overrides))


def test_curves_and_tables_match_the_runs_summaries(tiny_runs, tmp_path):
    out = plot.report(config(f'runs="{tiny_runs["root"]}"', f"out_dir={tmp_path}"))
    assert out["runs"] == len(ENCODERS) * len(SEEDS)
    for name in ("curves.png", "curves.pdf", "results.md", "results.csv", "comparisons.csv"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "curves.png").read_bytes()[:4] == b"\x89PNG"
    rows = {r["variant"]: r for r in csv.DictReader(open(tmp_path / "results.csv"))}
    md = (tmp_path / "results.md").read_text()
    for encoder, words in zip(ENCODERS, ("GRU-ODE", "GRU")):
        final = np.array([tiny_runs["summaries"][encoder, s]["final_eval"]["mean"] for s in SEEDS])
        row = rows[encoder]
        assert float(row["final_mean"]) == pytest.approx(final.mean(), rel=1e-9)
        assert float(row["final_std"]) == pytest.approx(final.std(ddof=1), rel=1e-9, abs=1e-9)
        assert row["seeds"] == "0 1" and row["task"] == "Pendulum-P"
        assert f"| Pendulum-P | {words} | 0, 1 |" in md
        assert f"{final.mean():.1f} ± {final.std(ddof=1):.1f} |" in md
    assert "GRU-ODE − GRU" in md and md == out["text"]


def test_the_mean_curve_is_the_mean_over_seeds_of_the_csv_logs(tiny_runs):
    from torchrl_gruode.analysis import align_curves, load_run

    frames, values = align_curves([load_run(tiny_runs["runs"]["gru", s]) for s in SEEDS])
    history = [tiny_runs["summaries"]["gru", s]["history"]["eval"] for s in SEEDS]
    assert frames.tolist() == [h["frames"] for h in history[0]] == [200, 400]
    np.testing.assert_allclose(values, [[h["mean"] for h in hist] for hist in history])


def test_bars_group_variants_by_their_config_not_their_folder(tiny_runs, tmp_path):
    # A copy of a gru run that "read dt on an irregular task": only run_info.json says so.
    src = tiny_runs["runs"]["gru", 0]
    fake = tmp_path / "runs" / "any-name"
    shutil.copytree(src / "logs", fake / "logs")
    info = json.loads((src / "run_info.json").read_text())
    info["config"]["encoder"]["use_env_dt"] = True
    info["config"]["env"]["options"] = {"dt_sampling": "uniform", "delta": 0.05}
    (fake / "run_info.json").write_text(json.dumps(info))

    out = plot.report(config(f'runs=["{tiny_runs["sweep"]}","{fake.parent}"]', "mode=bars",
                             f"out_dir={tmp_path / 'bars'}"))  # fmt: skip
    for name in ("bars.png", "bars.pdf", "curves.png", "curves.pdf"):
        assert (tmp_path / "bars" / name).stat().st_size > 0
    assert set(out["summary"]) == {
        ("Pendulum-P", "gruode"), ("Pendulum-P", "gru"), ("Pendulum-P-irregular", "gru+dt"),
    }  # fmt: skip
    assert "| Pendulum-P-irregular | GRU, dt as input | 0 |" in out["text"]
    assert "(n=1)" in out["text"]  # one seed: no std
    only = plot.report(config(f'runs="{fake.parent}"', "mode=bars", "labels=[gru+dt]",
                              f"out_dir={tmp_path / 'one'}"))  # fmt: skip
    assert only["summary"]["Pendulum-P-irregular", "gru+dt"]["final"]["values"] == [
        tiny_runs["summaries"]["gru", 0]["final_eval"]["mean"]
    ]


def test_command_line_writes_only_its_outputs(tiny_runs, tmp_path):
    work = tmp_path / "cwd"
    work.mkdir()
    out = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "plot.py"), f"runs={tiny_runs['sweep']}",
         "out_dir=figs", "mode=bars", "name=final", "precision=2"],
        cwd=work, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert (
        out.stdout.splitlines()[0] == "| Task | Variant | Seeds | AUC | Last 5 | Final | Commit |"
    )
    final = np.array([tiny_runs["summaries"]["gruode", s]["final_eval"]["mean"] for s in SEEDS])
    assert f"{final.mean():.2f} ± {final.std(ddof=1):.2f}" in out.stdout
    assert sorted(p.name for p in work.iterdir()) == ["figs"]  # no Hydra folders or logs
    names = sorted(p.name for p in (work / "figs").iterdir())
    assert names == ["comparisons.csv", "curves.pdf", "curves.png", "final.pdf", "final.png",
                     "results.csv", "results.md"]  # fmt: skip


def test_peer_mode_reference_points_and_returns_at_frames(tmp_path):
    runs = tmp_path / "peer" / "runs" / "Pendulum-V"
    frames = list(range(1000, 16000, 1000))
    for i, (folder, enc, algo) in enumerate((("lstm-td3", "lstm", "td3"), ("gru-td3", "gru", "td3"),
                                             ("gruode-td3", "gruode", "td3"),
                                             ("gruode-sac", "gruode", "sac"))):  # fmt: skip
        for seed in range(2):
            returns = [-1500.0 + 100 * k + 10 * i + seed for k in range(len(frames))]
            write_fake_run(runs / folder / f"seed{seed}", task="Pendulum-V", encoder=enc,
                           algo=algo, seed=seed, frames=frames, returns=returns)  # fmt: skip
    out = plot.report(
        config(
            f"runs={runs.parent}",
            f"out_dir={tmp_path / 'out'}",
            "reference=pomdp-baselines-lstm-td3",
            "at_frames=[2000,9000,12000,15000]",
            "at_window=[12000,15000]",
            "compare=[[gru-td3,lstm-td3],[gruode,gru-td3]]",
        )
    )
    assert {v for _, v in out["summary"]} == {"lstm-td3", "gru-td3", "gruode-td3", "gruode"}  # SAC: no suffix
    at = out["at_frames"]["Pendulum-V", "gru-td3"]
    assert at["at"][9000]["per_seed"] == [-1500.0 + 800 + 10, -1500.0 + 800 + 11]
    window = [np.mean([-1500.0 + 100 * k + 10 + s for k in (11, 12, 13, 14)]) for s in range(2)]
    assert at["window"]["per_seed"] == pytest.approx(window)
    table = (tmp_path / "out" / "at_frames.md").read_text()
    assert "| Pendulum-V | GRU, TD3 | 0, 1 |" in table and "mean of evals 12000-15000" in table
    row = next(r for r in csv.DictReader(open(tmp_path / "out" / "at_frames.csv"))
               if r["variant"] == "lstm-td3" and r["frames"] == "12000-15000")  # fmt: skip
    assert float(row["std"]) == pytest.approx(np.std([-1500.0 + 1250, -1500.0 + 1251], ddof=1))
    # the compared pairs at those frames: gru-td3 is 10 above lstm-td3 at every frame
    diffs = {(r["a"], r["b"], r["metric"]): r
             for r in csv.DictReader(open(tmp_path / "out" / "at_frames_comparisons.csv"))}  # fmt: skip
    assert set(diffs) == {(a, b, m) for a, b in (("gru-td3", "lstm-td3"), ("gruode", "gru-td3"))
                          for m in ("at 2000", "at 9000", "at 12000", "at 15000", "mean 12000-15000")}  # fmt: skip
    assert float(diffs["gru-td3", "lstm-td3", "at 9000"]["diff"]) == pytest.approx(10.0)
    assert float(diffs["gruode", "gru-td3", "mean 12000-15000"]["diff"]) == pytest.approx(20.0)
    assert diffs["gru-td3", "lstm-td3", "at 9000"]["n_a"] == "2"
    assert "| Pendulum-V | GRU, TD3 − LSTM, TD3 | 10.0 [" in table
    assert (tmp_path / "out" / "curves.png").stat().st_size > 0
    with pytest.raises(ValueError, match="unknown reference='nope'"):
        plot.report(config(f"runs={runs.parent}", f"out_dir={tmp_path / 'x'}", "reference=nope"))
    assert "| Pendulum-V | LSTM-TD3, pomdp-baselines (published, 1 run) | -1689.0 at 2000, -172.0 at 9000" in out["text"]
    with pytest.raises(ValueError, match="reference 'half' needs a level, or frames and returns; got keys"):
        plot.report(config(f"runs={runs.parent}", f"out_dir={tmp_path / 'x'}", "reference=half",
                           "+references.half={task:Pendulum-V,label:x,frames:[1]}"))  # fmt: skip


def test_no_runs_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no run with an evaluation"):
        plot.report(config(f"runs={tmp_path}", f"out_dir={tmp_path / 'out'}"))
    with pytest.raises(FileNotFoundError, match="no such run"):
        plot.report(config(f"runs={tmp_path / 'missing'}"))
    with pytest.raises(ValueError, match="mode must be"):
        plot.report(config(f"runs={tmp_path}", "mode=violin"))
    with pytest.raises(ValueError, match=r"formats must name some of \('png', 'pdf', 'svg'\), got formats=\['jpg'\]"):
        plot.report(config(f"runs={tmp_path}", "formats=[jpg]"))  # before any run is read


@pytest.mark.parametrize(
    "override, message",
    [
        ("n_boot=0", r"n_boot=0 is out of range: expected an integer >= 1"),
        ("level=1.5", r"level=1.5 is out of range: expected a number in \(0, 1\)"),
        ("precision=-1", r"precision=-1 is out of range: expected an integer >= 0"),
        ("compare=[gruode,gru]", r"compare takes a list of pairs, e.g. compare=\[\[gruode,gru\]\]"),
        ("+lables=[gru]", r"plot.py takes no option \['lables'\]"),
        ("+clip={Pendulum-V:[1,0]}", r"clip.Pendulum-V=\[1, 0\]: expected \[lo, hi\] with lo < hi"),
        ("label_keys=[loss.target_encoder]", r"label_keys entry 'loss.target_encoder' is no key of the training "
         r"config \(conf/train.yaml\); did you mean one of \['loss.target_encoders'"),
    ],
)
def test_bad_options_fail_before_any_run_is_read(tmp_path, override, message):
    # the folder does not exist: an option checked late would raise FileNotFoundError instead
    with pytest.raises(ValueError, match=message):
        plot.report(config(f"runs={tmp_path / 'missing'}", override))


def test_names_of_no_run_are_left_out_with_a_warning(tmp_path):
    write_fake_run(tmp_path / "runs" / "gru" / "seed0", task="Pendulum-V", encoder="gru", seed=0,
                   frames=[1000, 2000], returns=[-900.0, -800.0])  # fmt: skip
    with pytest.warns(UserWarning, match=r"no run has variant \['foo', 'pearl'\] \(left out\)"):
        out = plot.report(config(f"runs={tmp_path / 'runs'}", f"out_dir={tmp_path / 'out'}",
                                 "labels=[gru,foo]", "compare=[[gru,pearl]]", "formats=[png]"))  # fmt: skip
    assert out["runs"] == 1 and out["comparisons"] == []


def test_fixture_made_what_these_tests_assume(tiny_runs):
    assert tiny_runs["encoders"] == ENCODERS and tiny_runs["seeds"] == SEEDS


def _fake_variant(variant: str) -> dict:
    """write_fake_run's encoder, algo, use_env_dt and config keys of a variant name the analysis
    gives (``gru+dt-slac``, ``pearl``, ``gruode precision=bf16``)."""
    name, *keys = variant.split(" ")
    base, _, algo = name.partition("-")
    if base.removesuffix("+dt") in ("vrm", "pearl"):  # named after the algorithm
        algo, base = base.removesuffix("+dt"), "gru" + ("+dt" if base.endswith("+dt") else "")
    config = dict(k.split("=", 1) for k in keys)
    return {"encoder": base.removesuffix("+dt"), "algo": algo or "sac", "use_env_dt": base.endswith("+dt"),
            "config": config}  # fmt: skip


CAMPAIGN_PLOTS = sorted((ROOT / "docs" / "results" / "plots").glob("*.yaml"))


def test_the_campaigns_have_their_plot_configs():
    assert {p.stem for p in CAMPAIGN_PLOTS} == {"comparison_classic", "comparison_irregular", "meta", "precision"}


@pytest.mark.parametrize("path", CAMPAIGN_PLOTS, ids=lambda p: p.stem)
def test_each_results_plot_config_runs_on_runs_of_its_variants(path, tmp_path):
    """docs/results/plots/*.yaml (the tables and figures of the result issues) on fake
    runs of every task and variant it names: every variant gets its row, every pair its
    comparison, before any real run of the campaign has finished."""
    cfg = yaml.safe_load(path.read_text())
    assert cfg["labels"] and cfg["tasks"] and cfg["compare"], "a campaign's config names its variants"
    frames = list(range(1000, 6000, 1000))
    for i, variant in enumerate(cfg["labels"]):
        for task in cfg["tasks"]:
            for seed in range(2):
                returns = [(-1000.0 if "Pendulum" in task else 100.0) + 50 * k + 7 * i + seed
                           for k in range(len(frames))]  # fmt: skip
                write_fake_run(tmp_path / "runs" / task / variant / f"seed{seed}", task=task,
                               seed=seed, frames=frames, returns=returns,
                               irregular=task.endswith("-irregular"), **_fake_variant(variant))  # fmt: skip
    overrides = [f"runs=[{tmp_path / 'runs'}]", f"out_dir={tmp_path / 'out'}", "n_boot=200", "formats=[png]"]
    conf_dir = path.parent  # docs/results/plots: no runs/ folder, which Hydra would take for a group
    if path.stem == "precision":  # one through the documented command line (--config-dir)
        out = subprocess.run(
            [sys.executable, str(ROOT / "recipes" / "plot.py"), "--config-dir", str(conf_dir),
             "--config-name", path.stem, *overrides],
            cwd=tmp_path, capture_output=True, text=True, timeout=180,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
    else:  # the others in this process (the same composition: the campaign's folder, then conf/)
        with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
            composed = compose(path.stem, overrides=[f"hydra.searchpath=[file://{ROOT / 'conf'}]", *overrides])
        plot.report(composed)
    rows = list(csv.DictReader(open(tmp_path / "out" / "results.csv")))
    assert {(r["task"], r["variant"]) for r in rows} >= {(t, v) for t in cfg["tasks"] for v in cfg["labels"]}
    pairs = {(r["task"], r["a"], r["b"]) for r in csv.DictReader(open(tmp_path / "out" / "comparisons.csv"))}
    assert pairs >= {(t, a, b) for t in cfg["tasks"] for a, b in cfg["compare"]}
    stems = {"bars"} if cfg.get("mode") == "bars" else set()
    assert {p.stem for p in (tmp_path / "out").glob("*.png")} == {"curves"} | stems
    assert not list((tmp_path / "out").glob("*.pdf"))  # formats=[png]: no PDF
    if path.stem == "meta":  # the paper's reference returns, listed beside the table
        text = (tmp_path / "out" / "results.md").read_text()
        for row in ("| SemiCircle | Oracle, paper | 103.3 |", "| SemiCircle | Markovian, paper | 12.4 |",
                    "| Wind | Oracle, paper | 63.7 |", "| Wind | Markovian, paper | 18.4 |"):  # fmt: skip
            assert row in text, text
