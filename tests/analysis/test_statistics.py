"""analysis.statistics against closed forms and scipy."""

from __future__ import annotations

import math
import statistics as pystats

import numpy as np
import pytest
import scipy.special as scipy_special  # scipy comes with scikit-learn (the test extra)
import scipy.stats as scipy_stats

from torchrl_gruode.analysis import statistics as S


def test_normalised_auc_is_the_time_average_of_the_piecewise_linear_curve():
    assert S.normalised_auc([0, 100], [3.0, 3.0]) == 3.0  # a constant curve gives its value
    assert S.normalised_auc([0, 100], [0.0, 10.0]) == 5.0  # a ramp: the mean of its ends
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.integers(1, 50, size=20)).astype(float)
    y = rng.normal(size=20)
    ref = np.trapezoid(y, x) / (x[-1] - x[0])
    assert S.normalised_auc(x, y) == pytest.approx(ref, rel=1e-12)
    # a sub-span: the same integral of the interpolated curve on a fine grid
    lo, hi = x[2] + 0.5, x[15] - 0.25
    fine = np.linspace(lo, hi, 200001)
    ref = np.trapezoid(np.interp(fine, x, y), fine) / (hi - lo)
    assert S.normalised_auc(x, y, lo, hi) == pytest.approx(ref, rel=1e-6)
    with pytest.raises(ValueError, match="strictly increasing"):
        S.normalised_auc([0, 0], [1.0, 2.0])
    with pytest.raises(ValueError, match="within the eval frames"):
        S.normalised_auc([0, 10], [1.0, 2.0], start=-1)


def test_last_k_and_final():
    run = {"frames": np.arange(1, 8) * 1000, "returns": np.arange(7.0)}
    m = S.run_metrics(run, k=5)
    assert m["last_k"] == np.mean([2, 3, 4, 5, 6]) and m["final"] == 6.0
    with pytest.raises(ValueError, match="positive integer"):
        S.last_k_mean([1.0], k=0)


def test_describe_uses_ddof_1():
    values = [3.0, -1.0, 7.5, 2.25]
    d = S.describe(values)
    assert d["std"] == pytest.approx(pystats.stdev(values), rel=1e-12)
    assert d["mean"] == pytest.approx(pystats.mean(values)) and d["n"] == 4
    assert math.isnan(S.describe([1.0])["std"])


@pytest.mark.parametrize("a,b,x", [(0.5, 0.5, 0.3), (2.0, 3.0, 0.9), (10.0, 0.5, 0.99),
                                   (1.7, 0.5, 0.01), (30.0, 40.0, 0.45)])  # fmt: skip
def test_incomplete_beta_matches_scipy(a, b, x):
    assert S.regularized_incomplete_beta(a, b, x) == pytest.approx(
        scipy_special.betainc(a, b, x), rel=1e-10, abs=1e-14
    )


def test_t_tail_matches_scipy():
    for df in (1.0, 2.5, 3.4483, 10.0, 200.0):
        for t in (-4.0, -0.3, 0.0, 0.7, 2.5, 12.0):
            assert S.student_t_sf(t, df) == pytest.approx(
                scipy_stats.t.sf(t, df), rel=1e-9, abs=1e-15
            )


def test_welch_matches_scipy():
    rng = np.random.default_rng(1)
    for na, nb in ((3, 3), (3, 5), (5, 5), (12, 4)):
        a = rng.normal(0.0, 1.0, na)
        b = rng.normal(0.8, 3.0, nb)
        ours = S.welch_t_test(a, b)
        ref = scipy_stats.ttest_ind(a, b, equal_var=False)
        assert ours["t"] == pytest.approx(ref.statistic, rel=1e-10)
        assert ours["p"] == pytest.approx(ref.pvalue, rel=1e-8)
        assert ours["df"] == pytest.approx(ref.df, rel=1e-10)
    assert math.isnan(S.welch_t_test([1.0], [2.0, 3.0])["p"])
    assert math.isnan(S.welch_t_test([1.0, 1.0], [2.0, 2.0])["p"])


def test_bootstrap_ci_is_seeded_and_agrees_with_normal_theory_on_large_samples():
    rng = np.random.default_rng(2)
    a, b = rng.normal(1.0, 1.0, 200), rng.normal(0.0, 2.0, 200)
    ci = S.bootstrap_diff_ci(a, b, seed=0)
    assert ci == S.bootstrap_diff_ci(a, b, seed=0)
    assert ci != S.bootstrap_diff_ci(a, b, seed=1)
    se = math.sqrt(a.var(ddof=1) / 200 + b.var(ddof=1) / 200)
    diff = a.mean() - b.mean()
    assert ci[0] == pytest.approx(diff - 1.96 * se, abs=0.1 * se * 1.96 + 0.02)
    assert ci[1] == pytest.approx(diff + 1.96 * se, abs=0.1 * se * 1.96 + 0.02)
    narrow = S.bootstrap_diff_ci(a, b, level=0.5, seed=0)
    assert ci[0] < narrow[0] < narrow[1] < ci[1]
    with pytest.raises(ValueError, match="level must be in"):
        S.bootstrap_diff_ci(a, b, level=95)


def _run(task, variant, seed, frames, returns):
    return {"task": task, "variant": variant, "seed": seed, "commit": "c", "resumed": False,
            "frames": np.asarray(frames), "returns": np.asarray(returns, dtype=float),
            "final_frames": frames[-1]}  # fmt: skip


def test_summarize_compares_variants_on_the_frames_all_runs_of_a_task_cover():
    runs = [
        _run("T", "a", 0, [0, 10, 20], [0.0, 10.0, 100.0]),
        _run("T", "a", 1, [0, 10, 20], [0.0, 20.0, 100.0]),
        _run("T", "b", 0, [0, 10], [0.0, 10.0]),  # stopped early: the AUC span is [0, 10]
    ]
    s = S.summarize(runs, k=2)
    assert s["T", "a"]["span"] == (0.0, 10.0)
    assert s["T", "a"]["auc"]["values"] == [5.0, 10.0]
    assert s["T", "a"]["last_k"]["values"] == [55.0, 60.0]
    assert s["T", "a"]["final"]["std"] == 0.0
    out = S.compare(s, "T", "a", "b")
    assert out["auc"]["diff"] == pytest.approx(7.5 - 5.0)
    assert out["final"]["diff"] == 90.0 and out["final"]["n"] == (2, 1)
    with pytest.raises(KeyError, match="no runs of variant 'c'"):
        S.compare(s, "T", "a", "c")


def test_returns_at_frames_and_window():
    runs = [_run("P", "v", s, [2000, 9000, 12000, 13000, 15000], [-1600.0 + s, -170.0, -140.0,
                                                                  -150.0, -180.0 - 2 * s])
            for s in range(3)] + [_run("P", "v", 3, [2000, 9000], [-1500.0, -100.0])]  # fmt: skip
    with pytest.warns(UserWarning, match="different frames"):  # seed 3 is still going
        out = S.returns_at_frames(runs, [2000, 15000], window=(12000, 15000))["P", "v"]
    assert out["seeds"] == [0, 1, 2, 3]
    assert out["at"][2000]["per_seed"] == [-1600.0, -1599.0, -1598.0, -1500.0]
    assert out["at"][2000]["std"] == pytest.approx(np.std([-1600, -1599, -1598, -1500], ddof=1))
    assert math.isnan(out["at"][15000]["per_seed"][3]) and out["at"][15000]["n"] == 3
    assert out["window"]["per_seed"][:3] == [
        pytest.approx(np.mean([-140.0, -150.0, -180.0 - 2 * s])) for s in range(3)
    ]
    assert math.isnan(out["window"]["per_seed"][3])


def test_differences_at_frames_use_the_seeds_that_reached_them():
    runs = [_run("P", "a", s, [1000, 2000], [-1000.0 + 10 * s, -500.0 + 10 * s]) for s in range(3)]
    runs += [_run("P", "b", s, [1000, 2000], [-1100.0 - s, -700.0 - s]) for s in range(2)]
    runs += [_run("P", "b", 2, [1000], [-1102.0])]  # still going: no value at 2000
    with pytest.warns(UserWarning, match="different frames"):
        at = S.returns_at_frames(runs, [1000, 2000, 3000], window=(1000, 2000))
    summary = S.at_frames_summary(at)
    assert summary["P", "b"]["at 2000"]["values"] == [-700.0, -701.0]  # the NaN of seed 2 dropped
    assert summary["P", "b"]["mean 1000-2000"]["values"] == [-900.0, -901.0, -1102.0]
    out = S.compare(summary, "P", "a", "b", metrics=["at 1000", "at 2000", "at 3000"])
    assert out["at 1000"]["diff"] == pytest.approx(-990.0 - (-1101.0)) and out["at 1000"]["n"] == (3, 3)
    assert out["at 2000"]["diff"] == pytest.approx(-490.0 - (-700.5)) and out["at 2000"]["n"] == (3, 2)
    assert out["at 2000"]["p"] == pytest.approx(
        scipy_stats.ttest_ind([-500.0, -490.0, -480.0], [-700.0, -701.0], equal_var=False).pvalue)
    assert math.isnan(out["at 3000"]["diff"]) and out["at 3000"]["n"] == (0, 0)  # no run got there


def test_bootstrap_band_stays_within_the_seeds_and_the_clip():
    rng = np.random.default_rng(3)
    values = np.clip(rng.normal(900.0, 200.0, size=(5, 30)), 0.0, 1000.0)
    lo, hi = S.bootstrap_band(values, clip=(0.0, 1000.0))
    assert (hi <= 1000.0).all() and (lo >= 0.0).all() and (lo <= hi).all()
    assert (lo >= values.min(0) - 1e-9).all() and (hi <= values.max(0) + 1e-9).all()
    clipped_lo, clipped_hi = S.bootstrap_band(values, clip=(0.0, 950.0))
    assert clipped_hi.max() <= 950.0
