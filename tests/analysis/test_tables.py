"""analysis.tables: results.md and the CSVs carry exactly the statistics, seeds and commits."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from torchrl_gruode.analysis import load_runs, summarize, write_fake_run
from torchrl_gruode.analysis import tables as T


@pytest.fixture
def summary(tmp_path):
    rng = np.random.default_rng(0)
    frames = [1000 * i for i in range(1, 9)]
    commits = {0: "1" * 40, 1: "1" * 40, 2: None}
    for variant in ("gruode", "gru"):
        for seed in range(3):
            write_fake_run(tmp_path / variant / f"seed{seed}", task="Pendulum-V", encoder=variant,
                           seed=seed, frames=frames, returns=rng.normal(-500, 100, 8).tolist(),
                           commit=commits[seed] if variant == "gruode" else "2" * 40)  # fmt: skip
    return summarize(load_runs(tmp_path), k=5)


def test_results_table_rows_name_seeds_commits_and_the_summary_numbers(summary):
    lines = T.results_table(summary, precision=2).splitlines()
    assert lines[0] == "| Task | Variant | Seeds | AUC | Last 5 | Final | Commit |"
    gruode = [c.strip() for c in lines[2].strip("|").split("|")]
    gru = [c.strip() for c in lines[3].strip("|").split("|")]
    assert gruode[:3] == ["Pendulum-V", "GRU-ODE", "0, 1, 2"]
    assert gruode[-1] == "1111111111 (seeds 0, 1); unrecorded (seed 2)"
    assert gru[1] == "GRU" and gru[-1] == "2222222222"
    for row, variant in ((gruode, "gruode"), (gru, "gru")):
        for cell, metric in zip(row[3:6], ("auc", "last_k", "final")):
            values = summary["Pendulum-V", variant][metric]["values"]
            assert cell == f"{np.mean(values):.2f} ± {np.std(values, ddof=1):.2f}"


def test_comparisons_and_markdown(summary):
    rows = T.comparisons(summary, n_boot=2000)
    assert [(r["a"], r["b"]) for r in rows] == [("gruode", "gru")]  # the only pair present
    final = rows[0]["metrics"]["final"]
    a = summary["Pendulum-V", "gruode"]["final"]["values"]
    b = summary["Pendulum-V", "gru"]["final"]["values"]
    assert final["diff"] == pytest.approx(np.mean(a) - np.mean(b))
    assert final["ci"][0] < final["diff"] < final["ci"][1]
    text = T.results_markdown(summary, rows, n_boot=2000)
    assert "ddof=1" in text and "bootstrap CI" in text and "Welch" in text
    assert "2000 resamples of the seeds of each variant, seed 0]" in text
    assert "With 3 seeds a side (the fewest here)" in text  # 3 seeds of each variant
    seeded = T.comparisons(summary, n_boot=2000, seed=7)
    assert seeded[0]["metrics"]["final"]["ci"] != final["ci"]  # the bootstrap's seed counts
    assert "seed 7]" in T.results_markdown(summary, seeded, n_boot=2000, seed=7)
    lo, hi = final["ci"]
    assert f"{final['diff']:.1f} [{lo:.1f}, {hi:.1f}], p={final['p']:.3f}" in text
    with pytest.raises(ValueError, match="two variants"):
        T.comparisons(summary, [("gruode",)])


def test_a_single_seed_side_gets_no_interval(tmp_path):
    # one seed a side: every resample is that seed, so a bootstrap "interval" would be a point
    for variant, seeds in (("gruode", (0,)), ("gru", (0, 1))):
        for seed in seeds:
            write_fake_run(tmp_path / variant / f"seed{seed}", task="Wind", encoder=variant, seed=seed,
                           frames=[1000, 2000], returns=[float(seed), 2.0 + seed])  # fmt: skip
    summary = summarize(load_runs(tmp_path), k=1)
    final = T.comparisons(summary, n_boot=200)[0]["metrics"]["final"]
    assert final["diff"] == pytest.approx(2.0 - 2.5) and final["n"] == (1, 2)
    assert np.isnan(final["ci"]).all() and np.isnan(final["p"])
    text = T.results_markdown(summary, T.comparisons(summary, n_boot=200), n_boot=200)
    assert "| Wind | GRU-ODE − GRU | -0.5 (no CI: 1 and 2 seeds) |" in text
    assert "has no interval (no CI)" in text and "[nan" not in text


def test_csvs_round_trip(summary, tmp_path):
    path = T.results_csv(summary, tmp_path / "results.csv")
    rows = {r["variant"]: r for r in csv.DictReader(open(path))}
    cell = summary["Pendulum-V", "gru"]
    assert float(rows["gru"]["final_std"]) == pytest.approx(cell["final"]["std"], rel=1e-12)
    assert [float(v) for v in rows["gru"]["auc_values"].split()] == cell["auc"]["values"]
    assert rows["gruode"]["commits"].split() == ["1" * 40, "1" * 40, "unrecorded"]
    path = T.comparisons_csv(T.comparisons(summary, n_boot=500), tmp_path / "c.csv")
    metrics = [r["metric"] for r in csv.DictReader(open(path))]
    assert metrics == ["auc", "last_k", "final"]


def test_an_ablations_two_arms_are_compared_without_naming_them():
    from torchrl_gruode.analysis.statistics import describe

    s = {("T", v): {m: describe(x) for m in ("auc", "last_k", "final")}
         for v, x in (("gruode k=True", [2.0, 3.0]), ("gruode k=False", [0.0, 1.0]))}  # fmt: skip
    assert [(r["a"], r["b"]) for r in T.comparisons(s)] == [("gruode k=False", "gruode k=True")]
    assert T.comparisons(s, [("gruode", "gru")]) == []  # explicit pairs: no fallback
