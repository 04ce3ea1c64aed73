"""Statistics over seeds: per-run metrics, mean ± std (ddof=1), bootstrap CIs, Welch's t-test.

Per run (one seed), three summaries of its eval curve (:func:`run_metrics`):

* ``auc``: the area under the eval curve divided by the frame span it covers, so it
  reads as the mean eval return over training (:func:`normalised_auc`);
* ``last_k``: the mean of its last ``k`` evaluations (:func:`last_k_mean`);
* ``final``: its last evaluation.

Per variant, over seeds: mean ± std with ``ddof=1`` (the sample standard deviation;
:func:`describe`). Between two variants: the difference of their means, its bootstrap
95% confidence interval (seeds resampled with replacement within each variant, seeded;
:func:`bootstrap_diff_ci`) and Welch's unequal-variance t-test p-value
(:func:`welch_t_test`, closed form through the regularised incomplete beta function).

Examples:
    >>> a, b = [1.0, 2.0, 3.0], [4.0, 5.0, 7.0]
    >>> describe(a)["std"]  # ddof=1
    1.0
    >>> round(welch_t_test(a, b)["p"], 4)
    0.0419
    >>> lo, hi = bootstrap_diff_ci(a, b, seed=0)
    >>> bool(lo < -10 / 3 < hi < 0)
    True
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

__all__ = [
    "MIN_SEEDS_CI",
    "METRICS",
    "align_curves",
    "at_frames_summary",
    "bootstrap_band",
    "bootstrap_diff_ci",
    "compare",
    "describe",
    "last_k_mean",
    "normalised_auc",
    "regularized_incomplete_beta",
    "returns_at_frames",
    "run_metrics",
    "student_t_sf",
    "summarize",
    "welch_t_test",
]

#: The per-run metrics, with the words tables use for them.
METRICS = {
    "auc": "area under the eval curve / frame span",
    "last_k": "mean of the last k evaluations",
    "final": "final evaluation",
}

#: The fewest seeds a side for which :func:`compare` gives a bootstrap CI.
MIN_SEEDS_CI = 2


# --------------------------------------------------------------------------- per run
def normalised_auc(
    frames: Sequence[float],
    returns: Sequence[float],
    start: float | None = None,
    stop: float | None = None,
) -> float:
    """Trapezoidal area under ``returns(frames)`` over ``[start, stop]``, divided by its width.

    The result is the time-average of the (linearly interpolated) eval return over that
    span: a constant curve gives its value back. ``start``/``stop`` default to the
    first/last eval frame; the curve is interpolated at them.

    Raises:
        ValueError: ``frames`` not strictly increasing, empty, or the span outside it.

    Examples:
        >>> normalised_auc([0, 10, 20], [0.0, 10.0, 10.0])
        7.5
        >>> normalised_auc([0, 10, 20], [0.0, 10.0, 10.0], start=10)
        10.0
        >>> normalised_auc([5], [3.0])
        3.0
    """
    x = np.asarray(frames, dtype=np.float64)
    y = np.asarray(returns, dtype=np.float64)
    if x.ndim != 1 or len(x) == 0 or x.shape != y.shape:
        raise ValueError(
            f"frames and returns must be equal-length 1-D sequences, got {x.shape}, {y.shape}"
        )
    if np.any(np.diff(x) <= 0):
        raise ValueError(f"frames must be strictly increasing, got {x.tolist()}")
    start = float(x[0]) if start is None else float(start)
    stop = float(x[-1]) if stop is None else float(stop)
    if not (x[0] <= start <= stop <= x[-1]):
        raise ValueError(
            f"the span [{start}, {stop}] must lie within the eval frames [{x[0]}, {x[-1]}]"
        )
    if stop == start:
        return float(np.interp(start, x, y))
    inside = (x > start) & (x < stop)
    gx = np.concatenate([[start], x[inside], [stop]])
    gy = np.interp(gx, x, y)
    return float(np.sum((gy[1:] + gy[:-1]) * np.diff(gx)) / 2.0 / (stop - start))


def last_k_mean(returns: Sequence[float], k: int = 5) -> float:
    """The mean of the last ``k`` evaluations (all of them when there are fewer).

    Examples:
        >>> last_k_mean([0.0, 1.0, 2.0, 3.0], k=2)
        2.5
        >>> last_k_mean([4.0], k=5)
        4.0
    """
    if not isinstance(k, int) or k < 1:
        raise ValueError(f"k must be a positive integer, got k={k!r}")
    y = np.asarray(returns, dtype=np.float64)
    if len(y) == 0:
        raise ValueError("no evaluation to average")
    return float(y[-k:].mean())


def run_metrics(
    run: dict[str, Any], *, k: int = 5, span: tuple[float, float] | None = None
) -> dict[str, float]:
    """``auc``, ``last_k`` and ``final`` of one run (a dict with ``frames`` and ``returns``).

    ``span`` is the frame range of the AUC (default: the run's whole curve).

    Examples:
        >>> run = {"frames": np.array([0, 10, 20]), "returns": np.array([0.0, 10.0, 10.0])}
        >>> run_metrics(run, k=2)
        {'auc': 7.5, 'last_k': 10.0, 'final': 10.0}
    """
    start, stop = span if span is not None else (None, None)
    return {
        "auc": normalised_auc(run["frames"], run["returns"], start, stop),
        "last_k": last_k_mean(run["returns"], k),
        "final": float(np.asarray(run["returns"])[-1]),
    }


# --------------------------------------------------------------------------- over seeds
def describe(values: Iterable[float]) -> dict[str, Any]:
    """``mean``, ``std`` (ddof=1: the sample standard deviation; NaN for one value), ``n``.

    Examples:
        >>> describe([1.0, 3.0])
        {'mean': 2.0, 'std': 1.4142135623730951, 'n': 2, 'values': [1.0, 3.0]}
        >>> math.isnan(describe([5.0])["std"])
        True
    """
    v = np.asarray(list(values), dtype=np.float64)
    if len(v) == 0:
        raise ValueError("describe() needs at least one value")
    std = float(v.std(ddof=1)) if len(v) > 1 else float("nan")
    return {"mean": float(v.mean()), "std": std, "n": len(v), "values": v.tolist()}


def bootstrap_diff_ci(
    a: Sequence[float],
    b: Sequence[float],
    *,
    level: float = 0.95,
    n_boot: int = 10000,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap CI of ``mean(a) - mean(b)``, each sample resampled on its own.

    Seeded (``numpy.random.default_rng(seed)``), so the same inputs give the same
    interval. With 3 seeds a side the interval is optimistic (a bootstrap cannot see
    the spread of a population from 3 draws); read it with Welch's p beside it.

    Examples:
        >>> bootstrap_diff_ci([1.0, 1.0], [0.0, 0.0])
        (1.0, 1.0)
        >>> bootstrap_diff_ci([1.0, 2.0, 3.0], [0.0], seed=1) == bootstrap_diff_ci(
        ...     [1.0, 2.0, 3.0], [0.0], seed=1)
        True
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got level={level!r}")
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        raise ValueError(f"both samples need values, got {len(a)} and {len(b)}")
    rng = np.random.default_rng(seed)
    ma = a[rng.integers(0, len(a), size=(n_boot, len(a)))].mean(1)
    mb = b[rng.integers(0, len(b), size=(n_boot, len(b)))].mean(1)
    tail = (1.0 - level) / 2.0 * 100.0
    lo, hi = np.percentile(ma - mb, [tail, 100.0 - tail])
    return float(lo), float(hi)


def regularized_incomplete_beta(a: float, b: float, x: float) -> float:
    """``I_x(a, b)``, by the continued fraction of the incomplete beta (modified Lentz).

    Examples:
        >>> round(regularized_incomplete_beta(2.0, 3.0, 0.4), 10)  # the Beta(2, 3) CDF at 0.4
        0.5248
        >>> regularized_incomplete_beta(1.0, 1.0, 0.25)  # the uniform CDF
        0.25
    """
    if not (a > 0 and b > 0):
        raise ValueError(f"a and b must be positive, got a={a}, b={b}")
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"x must be in [0, 1], got x={x}")
    if x in (0.0, 1.0):
        return float(x)
    if x > (a + 1.0) / (a + b + 2.0):  # the fraction converges fast on this side only
        return 1.0 - regularized_incomplete_beta(b, a, 1.0 - x)
    log_front = (
        math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x)
        + b * math.log1p(-x)
    )  # fmt: skip
    tiny, eps = 1e-300, 1e-15
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    f = d
    for m in range(1, 10000):
        for numerator in (
            m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1)),
        ):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            f *= c * d
        if abs(c * d - 1.0) < eps:
            break
    return float(math.exp(log_front) * f / a)


def student_t_sf(t: float, df: float) -> float:
    """``P(T > t)`` for Student's t with ``df`` degrees of freedom (``df`` may be fractional).

    Examples:
        >>> student_t_sf(0.0, 3.0)
        0.5
        >>> round(student_t_sf(1.0, 1.0), 10)  # Cauchy: 1/2 - atan(1)/pi
        0.25
    """
    if not df > 0:
        raise ValueError(f"df must be positive, got df={df}")
    tail = 0.5 * regularized_incomplete_beta(df / 2.0, 0.5, df / (df + t * t))
    return tail if t >= 0 else 1.0 - tail


def welch_t_test(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Welch's two-sided t-test of equal means (unequal variances): ``t``, ``df``, ``p``.

    NaN where it is undefined (fewer than 2 values a side, or both variances 0).

    Examples:
        >>> out = welch_t_test([1.0, 2.0, 3.0], [4.0, 5.0, 7.0])
        >>> round(out["t"], 4), round(out["df"], 4), round(out["p"], 4)
        (-3.1623, 3.4483, 0.0419)
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    nan = {"t": float("nan"), "df": float("nan"), "p": float("nan")}
    if len(a) < 2 or len(b) < 2:
        return nan
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    if va + vb == 0:
        return nan
    t = float((a.mean() - b.mean()) / math.sqrt(va + vb))
    df = float((va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1)))
    return {"t": t, "df": df, "p": min(1.0, 2.0 * student_t_sf(abs(t), df))}


# --------------------------------------------------------------------------- over runs
def _common_span(runs: Sequence[dict[str, Any]]) -> tuple[float, float]:
    start = max(float(r["frames"][0]) for r in runs)
    stop = min(float(r["frames"][-1]) for r in runs)
    if start > stop:
        raise ValueError(
            f"the runs' eval curves share no frame range (latest start {start}, "
            f"earliest end {stop})"
        )
    return start, stop


def summarize(
    runs: Sequence[dict[str, Any]], *, k: int = 5
) -> dict[tuple[str, str], dict[str, Any]]:
    """Per ``(task, variant)``: each metric's :func:`describe` over seeds, and provenance.

    The AUC of every run of a task is taken over the frame span all the task's runs
    cover (so variants are compared on the same frames); ``last_k`` and ``final`` use
    each run's own last evaluations. Each entry also holds ``seeds``, ``commits``
    (one per seed), ``resumed`` (seeds resumed from a checkpoint), ``frames`` (each
    seed's last eval frame), ``span`` (the AUC's) and ``k``.

    Examples:
        >>> runs = [{"task": "T", "variant": "gru", "seed": s, "commit": "abc", "resumed": False,
        ...          "frames": np.array([0, 10]), "returns": np.array([0.0, 2.0 * s]),
        ...          "final_frames": 10} for s in (1, 2)]
        >>> cell = summarize(runs, k=1)["T", "gru"]
        >>> cell["auc"]["mean"], cell["final"]["values"], cell["seeds"], cell["span"]
        (1.5, [2.0, 4.0], [1, 2], (0.0, 10.0))
    """
    from torchrl_gruode.analysis.runs import group_runs

    groups = group_runs(runs)
    spans = {
        task: _common_span([r for r in runs if r["task"] == task])
        for task in {t for t, _ in groups}
    }
    out = {}
    for (task, variant), members in groups.items():
        metrics = [run_metrics(r, k=k, span=spans[task]) for r in members]
        cell: dict[str, Any] = {m: describe(x[m] for x in metrics) for m in METRICS}
        cell.update(
            seeds=[r["seed"] for r in members],
            commits=[r.get("commit", "unrecorded") for r in members],
            resumed=[r["seed"] for r in members if r.get("resumed")],
            frames=[int(r["final_frames"]) for r in members],
            span=spans[task],
            k=k,
        )
        out[task, variant] = cell
    return out


def compare(
    summary: dict[tuple[str, str], dict[str, Any]],
    task: str,
    a: str,
    b: str,
    *,
    metrics: Sequence[str] = tuple(METRICS),
    level: float = 0.95,
    n_boot: int = 10000,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """Per metric: ``diff`` = mean(a) - mean(b) over seeds, its bootstrap ``ci`` and Welch ``p``.

    With fewer than :data:`MIN_SEEDS_CI` seeds on a side the ``ci`` (and ``p``) are NaN:
    resampling one seed gives it back every time, so the interval would be a point that
    only looks certain. ``n`` holds the seed counts of the two sides.

    Raises:
        KeyError: ``(task, a)`` or ``(task, b)`` is not in ``summary``.

    Examples:
        >>> s = {("T", "x"): {"final": describe([3.0, 4.0, 5.0])},
        ...      ("T", "y"): {"final": describe([1.0, 2.0, 3.0])}}
        >>> out = compare(s, "T", "x", "y", metrics=["final"])["final"]
        >>> out["diff"], bool(out["ci"][0] <= 2.0 <= out["ci"][1]), round(out["p"], 4)
        (2.0, True, 0.0705)
        >>> one = compare({("T", "x"): {"final": describe([3.0])}, ("T", "y"): {"final": describe([1.0])}},
        ...               "T", "x", "y", metrics=["final"])["final"]
        >>> one["diff"], one["ci"], one["n"]
        (2.0, (nan, nan), (1, 1))
    """
    for variant in (a, b):
        if (task, variant) not in summary:
            have = sorted(v for t, v in summary if t == task)
            raise KeyError(f"no runs of variant {variant!r} on {task!r}; it has {have}")
    out = {}
    for metric in metrics:
        va = summary[task, a][metric]["values"]
        vb = summary[task, b][metric]["values"]
        if not len(va) or not len(vb):  # a side without values (e.g. a frame it never reached)
            nan = float("nan")
            out[metric] = {"diff": nan, "ci": (nan, nan), "p": nan, "n": (len(va), len(vb)),
                           "level": level}  # fmt: skip
            continue
        # a side of one seed never varies under resampling: its "interval" would be a point
        enough = min(len(va), len(vb)) >= MIN_SEEDS_CI
        out[metric] = {
            "diff": float(np.mean(va) - np.mean(vb)),
            "ci": bootstrap_diff_ci(va, vb, level=level, n_boot=n_boot, seed=seed)
            if enough else (float("nan"), float("nan")),
            "p": welch_t_test(va, vb)["p"],
            "n": (len(va), len(vb)),
            "level": level,
        }
    return out


def returns_at_frames(
    runs: Sequence[dict[str, Any]],
    frames: Sequence[int],
    *,
    window: tuple[float, float] | None = None,
) -> dict[tuple[str, str], dict[str, Any]]:
    """Per ``(task, variant)``: the eval return of each seed at given frames, and over seeds.

    A seed's value at a frame is its evaluation at that frame (NaN when it has none
    there); each frame gets :func:`describe` over the seeds that have it. With
    ``window=(lo, hi)``, also the mean of each seed's evaluations with
    ``lo <= frame <= hi`` and its description over seeds.

    Returns:
        ``{(task, variant): {"seeds": [...], "at": {frame: {"per_seed": [...], **describe}},
        "window": {"range": (lo, hi), "per_seed": [...], **describe} or None}}``.

    Examples:
        >>> runs = [{"task": "T", "variant": "v", "seed": s, "final_frames": 3,
        ...          "frames": np.array([1, 2, 3]), "returns": np.array([1.0, 2.0, 3.0]) + s}
        ...         for s in (0, 1)]
        >>> out = returns_at_frames(runs, [2], window=(2, 3))["T", "v"]
        >>> out["at"][2]["per_seed"], out["at"][2]["mean"], out["window"]["per_seed"]
        ([2.0, 3.0], 2.5, [2.5, 3.5])
    """
    from torchrl_gruode.analysis.runs import group_runs

    if window is not None and not window[0] <= window[1]:
        raise ValueError(f"window must be (lo, hi) with lo <= hi, got {window!r}")
    out = {}
    for key, members in group_runs(runs).items():
        at = {}
        for frame in frames:
            per_seed = []
            for r in members:
                hit = np.flatnonzero(np.asarray(r["frames"]) == frame)
                per_seed.append(float(r["returns"][hit[-1]]) if len(hit) else float("nan"))
            have = [v for v in per_seed if not math.isnan(v)]
            stats = describe(have) if have else {"mean": math.nan, "std": math.nan, "n": 0}
            at[int(frame)] = {"per_seed": per_seed, **stats}
        win = None
        if window is not None:
            per_seed = []
            for r in members:
                f = np.asarray(r["frames"])
                inside = (f >= window[0]) & (f <= window[1])
                per_seed.append(float(np.mean(r["returns"][inside])) if inside.any() else math.nan)
            have = [v for v in per_seed if not math.isnan(v)]
            stats = describe(have) if have else {"mean": math.nan, "std": math.nan, "n": 0}
            win = {"range": tuple(window), "per_seed": per_seed, **stats}
        out[key] = {"seeds": [r["seed"] for r in members], "at": at, "window": win}
    return out


def at_frames_summary(
    table: dict[tuple[str, str], dict[str, Any]],
) -> dict[tuple[str, str], dict[str, dict[str, Any]]]:
    """:func:`returns_at_frames` as a summary that :func:`compare` reads: a metric per frame.

    The metrics are ``"at <frame>"`` per frame and ``"mean <lo>-<hi>"`` for the window,
    each ``{"values": [...]}`` over the seeds that have a value there (NaNs dropped), so
    that the differences at given frames get the same bootstrap CI and Welch p as the
    per-run metrics.

    Examples:
        >>> runs = [{"task": "T", "variant": v, "seed": s, "final_frames": 2,
        ...          "frames": np.array([1, 2]), "returns": np.array([1.0, 2.0]) + s + off}
        ...         for v, off in (("x", 2.0), ("y", 0.0)) for s in (0, 1, 2)]
        >>> summary = at_frames_summary(returns_at_frames(runs, [2], window=(1, 2)))
        >>> sorted(summary["T", "x"]), summary["T", "x"]["at 2"]["values"]
        (['at 2', 'mean 1-2'], [4.0, 5.0, 6.0])
        >>> compare(summary, "T", "x", "y", metrics=["at 2"])["at 2"]["diff"]
        2.0
    """
    out = {}
    for key, row in table.items():
        cells = {f"at {frame}": stats["per_seed"] for frame, stats in row["at"].items()}
        if row["window"] is not None:
            lo, hi = row["window"]["range"]
            cells[f"mean {lo:g}-{hi:g}"] = row["window"]["per_seed"]
        out[key] = {m: {"values": [v for v in vals if not math.isnan(v)]}
                    for m, vals in cells.items()}  # fmt: skip
    return out


# --------------------------------------------------------------------------- curves
def align_curves(runs: Sequence[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """``(grid, values [n_runs, len(grid)])``: the runs' eval curves on one frame grid.

    The grid is the union of their eval frames within the range every run covers; each
    run is linearly interpolated on it (exact where the runs share frames).

    Examples:
        >>> a = {"frames": np.array([0, 10, 20]), "returns": np.array([0.0, 2.0, 4.0])}
        >>> b = {"frames": np.array([0, 10]), "returns": np.array([2.0, 4.0])}
        >>> grid, values = align_curves([a, b])
        >>> grid.tolist(), values.tolist()
        ([0, 10], [[0.0, 2.0], [2.0, 4.0]])
    """
    lo, hi = _common_span(runs)
    grid = np.unique(np.concatenate([np.asarray(r["frames"]) for r in runs]))
    grid = grid[(grid >= lo) & (grid <= hi)]
    values = np.stack([np.interp(grid, r["frames"], r["returns"]) for r in runs])
    return grid, values


def bootstrap_band(
    values: np.ndarray,
    *,
    level: float = 0.95,
    n_boot: int = 2000,
    seed: int = 0,
    clip: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise percentile bootstrap CI of the mean over rows of ``values [n_seeds, T]``.

    Seeds are resampled with replacement (the same resample at every frame); the band
    is clipped to ``clip=(lo, hi)`` (a task's return range) when given.

    Examples:
        >>> v = np.array([[0.0, 900.0], [2.0, 1000.0], [4.0, 1000.0]])
        >>> lo, hi = bootstrap_band(v, clip=(0.0, 1000.0))
        >>> bool((lo <= v.mean(0)).all() and (v.mean(0) <= hi).all() and hi.max() <= 1000.0)
        True
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2 or len(values) == 0:
        raise ValueError(f"values must be [n_seeds, T] with n_seeds >= 1, got {values.shape}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(values), size=(n_boot, len(values)))
    means = values[idx].mean(1)
    tail = (1.0 - level) / 2.0 * 100.0
    lo, hi = np.percentile(means, [tail, 100.0 - tail], axis=0)
    if clip is not None:
        lo, hi = np.clip(lo, *clip), np.clip(hi, *clip)
    return lo, hi
