"""Tables generated from the statistics, never typed: results.md, results.csv, comparisons.

* :func:`results_table`: one row per (task, variant): its seeds, the mean ± std
  (ddof=1) over them of the AUC, the mean of the last k evaluations and the final
  evaluation, and the commit(s) that produced the runs (``run_info.json``'s
  ``git.commit``; ``unrecorded`` for runs older than that key);
* :func:`comparison_table`: per task and pair of variants, the difference of the means,
  its bootstrap 95% CI and Welch's p, for each metric;
* :func:`at_frames_table`: the eval return at given frames, per seed and mean ± std,
  and the mean over a window of evaluations;
* :func:`latent_table`: the latent probes' held-out R² over seeds, the context and its
  controls;
* :func:`results_markdown` puts the first two together with the notes that say what
  each number is; the ``*_csv`` writers give the same numbers to programs.

Examples:
    >>> from torchrl_gruode.analysis.statistics import describe
    >>> cell = {m: describe([1.0, 3.0]) for m in ("auc", "last_k", "final")}
    >>> cell.update(seeds=[0, 1], commits=["unrecorded"] * 2, resumed=[], frames=[10, 10],
    ...             span=(0.0, 10.0), k=5)
    >>> print(results_table({("Pendulum-V", "gru"): cell}))
    | Task | Variant | Seeds | AUC | Last 5 | Final | Commit |
    |---|---|---|---:|---:|---:|---|
    | Pendulum-V | GRU | 0, 1 | 2.0 ± 1.4 | 2.0 ± 1.4 | 2.0 ± 1.4 | unrecorded |
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from torchrl_gruode.analysis.curves import variant_name
from torchrl_gruode.analysis.runs import order_tasks, order_variants
from torchrl_gruode.analysis.statistics import METRICS, MIN_SEEDS_CI, compare, describe

__all__ = [
    "DEFAULT_PAIRS",
    "at_frames_csv",
    "at_frames_table",
    "comparison_table",
    "comparisons",
    "comparisons_csv",
    "commit_text",
    "latent_table",
    "results_csv",
    "results_markdown",
    "results_table",
]

#: Pairs compared by default (first minus second), where a task has both.
DEFAULT_PAIRS = (
    ("gruode", "gru"),
    ("gruode", "lstm"),
    ("gru", "lstm"),
    ("gruode+dt", "gruode"),
    ("gruode+dt", "gru+dt"),
    ("gruode+dt", "gru"),
    ("gru+dt", "gru"),
    ("gruode-td3", "gru-td3"),
    ("gruode-td3", "lstm-td3"),
    ("gru-td3", "lstm-td3"),
    ("gruode", "gruode-td3"),
    ("gruode", "vrm"),  # the model-based baselines (Figures 2 and 6)
    ("gruode", "gru-slac"),
    ("gruode+dt", "vrm+dt"),
    ("gruode+dt", "gru+dt-slac"),
)
_HEAD = {"auc": "AUC", "last_k": "Last {k}", "final": "Final"}


def _fmt(value: float, precision: int) -> str:
    return "nan" if value is None or math.isnan(value) else f"{value:.{precision}f}"


def _cell(stats: Mapping[str, Any], precision: int) -> str:
    if stats["n"] < 2:
        return f"{_fmt(stats['mean'], precision)} (n=1)"
    return f"{_fmt(stats['mean'], precision)} ± {_fmt(stats['std'], precision)}"


def commit_text(commits: Sequence[str], seeds: Sequence[Any], width: int = 10) -> str:
    """The commits of a row: one short hash when all seeds share it, else hash (seeds) each.

    Examples:
        >>> commit_text(["0123456789abcdef", "0123456789abcdef"], [0, 1])
        '0123456789'
        >>> commit_text(["0123456789abcdef", "unrecorded"], [0, 1])
        '0123456789 (seed 0); unrecorded (seed 1)'
    """
    short = [c if c == "unrecorded" else c[:width] + ("+dirty" if c.endswith("+dirty") else "")
             for c in commits]  # fmt: skip
    distinct = list(dict.fromkeys(short))
    if len(distinct) == 1:
        return distinct[0]
    parts = []
    for c in distinct:
        own = [str(s) for s, x in zip(seeds, short) if x == c]
        parts.append(f"{c} (seed{'s' if len(own) > 1 else ''} {', '.join(own)})")
    return "; ".join(parts)


def _keys(summary, tasks, variants):
    tasks = order_tasks({t for t, _ in summary}, tasks) if tasks is None else list(tasks)
    variants = (
        order_variants({v for _, v in summary}, variants) if variants is None else list(variants)
    )
    return [(t, v) for t in tasks for v in variants if (t, v) in summary]


def results_table(
    summary: Mapping[tuple[str, str], Mapping[str, Any]],
    *,
    tasks: Sequence[str] | None = None,
    variants: Sequence[str] | None = None,
    names: Mapping[str, str] | None = None,
    precision: int = 1,
    bold_best: bool = False,
) -> str:
    """Markdown: ``Task | Variant | Seeds | AUC | Last k | Final | Commit``, a row per cell.

    Cells are mean ± std over seeds (ddof=1; ``(n=1)`` for a single seed). Seeds resumed
    from a checkpoint are marked ``r``. ``bold_best`` bolds each task's best mean per
    metric.

    Examples:
        >>> from torchrl_gruode.analysis.statistics import describe
        >>> def cell(v):
        ...     c = {m: describe(v) for m in ("auc", "last_k", "final")}
        ...     c.update(seeds=[0], commits=["abc"], resumed=[0], frames=[1], span=(0, 1), k=3)
        ...     return c
        >>> s = {("T", "gru"): cell([1.0]), ("T", "mlp"): cell([0.0])}
        >>> print(results_table(s, bold_best=True).splitlines()[2])
        | T | GRU | 0r | **1.0 (n=1)** | **1.0 (n=1)** | **1.0 (n=1)** | abc |
    """
    keys = _keys(summary, tasks, variants)
    if not keys:
        return "(no runs)"
    k = next(iter(summary.values()))["k"]
    heads = [_HEAD[m].format(k=k) for m in METRICS]
    lines = [
        "| Task | Variant | Seeds | " + " | ".join(heads) + " | Commit |",
        "|---|---|---|" + "---:|" * len(heads) + "---|",
    ]
    best = {}
    for task in {t for t, _ in keys}:
        for m in METRICS:
            best[task, m] = max(summary[t, v][m]["mean"] for t, v in keys if t == task)
    for task, variant in keys:
        cell = summary[task, variant]
        seeds = ", ".join(f"{s}{'r' if s in cell['resumed'] else ''}" for s in cell["seeds"])
        values = []
        for m in METRICS:
            text = _cell(cell[m], precision)
            n_in_task = sum(1 for t, _ in keys if t == task)
            if bold_best and n_in_task > 1 and cell[m]["mean"] == best[task, m]:
                text = f"**{text}**"
            values.append(text)
        commit = commit_text(cell["commits"], cell["seeds"])
        lines.append(f"| {task} | {variant_name(variant, names)} | {seeds} | "
                     + " | ".join(values) + f" | {commit} |")  # fmt: skip
    return "\n".join(lines)


def comparisons(
    summary: Mapping[tuple[str, str], Mapping[str, Any]],
    pairs: Sequence[Sequence[str]] | None = None,
    *,
    tasks: Sequence[str] | None = None,
    metrics: Sequence[str] | None = None,
    level: float = 0.95,
    n_boot: int = 10000,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """:func:`~torchrl_gruode.analysis.statistics.compare` of each pair on each task having both.

    ``pairs=None``: :data:`DEFAULT_PAIRS`, and a task with exactly two variants none of
    them pairs is compared as its two variants in table order (an ablation's two arms).
    ``metrics=None``: :data:`~torchrl_gruode.analysis.statistics.METRICS`; others name
    the summary's own keys (e.g. those of
    :func:`~torchrl_gruode.analysis.statistics.at_frames_summary`).
    Returns a list of ``{"task", "a", "b", "metrics": compare(...)}`` in task order.

    Examples:
        >>> from torchrl_gruode.analysis.statistics import describe
        >>> s = {("T", v): {m: describe(x) for m in ("auc", "last_k", "final")}
        ...      for v, x in (("gruode", [2.0, 3.0]), ("gru", [0.0, 1.0]))}
        >>> [(c["task"], c["a"], c["b"], c["metrics"]["final"]["diff"]) for c in comparisons(s)]
        [('T', 'gruode', 'gru', 2.0)]
    """
    for pair in pairs or ():
        if len(pair) != 2:
            raise ValueError(f"each pair must name two variants, got {list(pair)!r}")
    out = []
    for task in order_tasks({t for t, _ in summary}, tasks) if tasks is None else tasks:
        have = order_variants({v for t, v in summary if t == task})
        chosen = [(a, b) for a, b in (pairs or DEFAULT_PAIRS) if a in have and b in have]
        if pairs is None and not chosen and len(have) == 2:
            chosen = [tuple(have)]
        for a, b in chosen:
            if (task, a) in summary and (task, b) in summary:
                stats = compare(summary, task, a, b, metrics=tuple(metrics or METRICS),
                                level=level, n_boot=n_boot, seed=seed)  # fmt: skip
                out.append({"task": task, "a": a, "b": b, "metrics": stats})
    return out


def comparison_table(
    rows: Sequence[Mapping[str, Any]],
    *,
    names: Mapping[str, str] | None = None,
    precision: int = 1,
    k: int = 5,
) -> str:
    """Markdown: ``Task | Difference | AUC | Last k | Final``, each cell ``diff [lo, hi], p``.

    ``diff`` is mean(a) - mean(b) over seeds, ``[lo, hi]`` its bootstrap CI and ``p``
    Welch's two-sided p-value. The columns are the rows' metrics (the per-run ones, or
    e.g. ``at 10000``); a metric a side has no value of reads ``-``, and one with a single
    seed on a side reads ``diff (no CI: n_a and n_b seeds)``.

    Examples:
        >>> from torchrl_gruode.analysis.statistics import describe
        >>> s = {("T", v): {m: describe(x) for m in ("auc", "last_k", "final")}
        ...      for v, x in (("gruode", [2.0, 3.0]), ("gru", [0.0, 1.0]))}
        >>> print(comparison_table(comparisons(s)).splitlines()[2])
        | T | GRU-ODE − GRU | 2.0 [1.0, 3.0], p=0.106 | 2.0 [1.0, 3.0], p=0.106 | 2.0 [1.0, 3.0], p=0.106 |
    """
    if not rows:
        return "(no pair of variants to compare)"
    metrics = list(rows[0]["metrics"])
    heads = [_HEAD[m].format(k=k) if m in _HEAD else m for m in metrics]
    lines = [
        "| Task | Difference | " + " | ".join(heads) + " |",
        "|---|---|" + "---:|" * len(heads),
    ]
    for row in rows:
        cells = []
        for m in metrics:
            c = row["metrics"][m]
            if math.isnan(c["diff"]):
                cells.append("-")
                continue
            lo, hi = c["ci"]
            if math.isnan(lo):  # too few seeds a side for an interval (statistics.compare)
                n_a, n_b = c["n"]
                cells.append(f"{_fmt(c['diff'], precision)} (no CI: {n_a} and {n_b} seeds)")
                continue
            p = "nan" if math.isnan(c["p"]) else f"{c['p']:.3f}"
            cells.append(f"{_fmt(c['diff'], precision)} [{_fmt(lo, precision)}, "
                         f"{_fmt(hi, precision)}], p={p}")  # fmt: skip
        pair = f"{variant_name(row['a'], names)} − {variant_name(row['b'], names)}"
        lines.append(f"| {row['task']} | {pair} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _few_seeds_text(fewest: int) -> str:
    """What the fewest seeds a side of a comparison table mean for its intervals."""
    optimistic = "a bootstrap CI is optimistic: too narrow."
    if fewest < MIN_SEEDS_CI:
        return ("A difference with a single seed on a side has no interval (no CI): resampling "
                f"one seed gives it back every time. With few seeds a side {optimistic}")  # fmt: skip
    return f"With {fewest} seeds a side (the fewest here) {optimistic}"


def comparisons_csv(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """One line per (task, pair, metric): ``diff``, CI bounds, Welch ``p``, seed counts.

    Examples:
        >>> import tempfile
        >>> from torchrl_gruode.analysis.statistics import describe
        >>> s = {("T", v): {m: describe(x) for m in ("auc", "last_k", "final")}
        ...      for v, x in (("gruode", [2.0, 3.0]), ("gru", [0.0, 1.0]))}
        >>> path = comparisons_csv(comparisons(s), Path(tempfile.mkdtemp()) / "c.csv")
        >>> path.read_text().splitlines()[1].split(",")[:8]
        ['T', 'gruode', 'gru', 'auc', '2.0', '1.0', '3.0', '0.95']
    """
    path = Path(path)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["task", "a", "b", "metric", "diff", "ci_lo", "ci_hi", "level", "p",
                         "n_a", "n_b"])  # fmt: skip
        for row in rows:
            for m, c in row["metrics"].items():
                writer.writerow([row["task"], row["a"], row["b"], m, c["diff"], *c["ci"],
                                 c["level"], c["p"], *c["n"]])  # fmt: skip
    return path


def results_markdown(
    summary: Mapping[tuple[str, str], Mapping[str, Any]],
    rows: Sequence[Mapping[str, Any]] = (),
    *,
    tasks: Sequence[str] | None = None,
    variants: Sequence[str] | None = None,
    names: Mapping[str, str] | None = None,
    precision: int = 1,
    bold_best: bool = False,
    level: float = 0.95,
    n_boot: int = 10000,
    seed: int = 0,
    reference: Sequence[Mapping[str, Any]] = (),
) -> str:
    """results.md: the results table, the comparisons and what every number is.

    ``level``, ``n_boot`` and ``seed`` are the ones the comparisons ``rows`` were made
    with (:func:`comparisons`); the text states them and the fewest seeds a side.
    ``reference``: published results of the tasks (as :func:`~torchrl_gruode.analysis.curves.curves_figure`'s:
    a ``"level"`` or ``"frames"`` and ``"returns"``), listed under the table, beside it.

    Examples:
        >>> from torchrl_gruode.analysis.statistics import describe
        >>> cell = {m: describe([1.0, 3.0]) for m in ("auc", "last_k", "final")}
        >>> cell.update(seeds=[0, 1], commits=["c"] * 2, resumed=[], frames=[10, 10],
        ...             span=(0.0, 10.0), k=5)
        >>> text = results_markdown({("T", "gru"): cell})
        >>> "ddof=1" in text and "| T | GRU | 0, 1 |" in text
        True
        >>> text = results_markdown({("T", "gru"): cell}, reference=[{"task": "T", "level": 9.5, "label": "Oracle"}])
        >>> "| T | Oracle | 9.5 |" in text
        True
    """
    k = next(iter(summary.values()))["k"] if summary else 5
    text = [results_table(summary, tasks=tasks, variants=variants, names=names,
                          precision=precision, bold_best=bold_best)]  # fmt: skip
    spans = {t: cell["span"] for (t, _), cell in summary.items()}
    if len(set(spans.values())) == 1:
        span = next(iter(spans.values()))
        span_text = f"frames {span[0]:.0f}-{span[1]:.0f} on every task"
    else:
        span_text = "; ".join(f"{t} {spans[t][0]:.0f}-{spans[t][1]:.0f}"
                              for t in order_tasks(spans))  # fmt: skip
    budgets = sorted({f for cell in summary.values() for f in cell["frames"]})
    text.append(
        "\nMean ± std over seeds (std with ddof=1, the sample standard deviation). "
        "AUC: the area under each seed's eval curve divided by its frame span (a mean "
        f"eval return over training; {span_text}). Last {k}: the mean of each "
        f"seed's last {k} evaluations. Final: each seed's last evaluation "
        f"(at {', '.join(map(str, budgets))} frames). Seeds marked r were resumed from a "
        "checkpoint. Commit: run_info.json's git.commit (unrecorded: the run predates it)."
    )
    if rows:
        fewest = min(min(c["n"]) for row in rows for c in row["metrics"].values())
        text.append("\n" + comparison_table(rows, names=names, precision=precision, k=k))
        text.append(
            f"\nDifference of the means over seeds (first minus second) [{round(level * 100)}% "
            f"bootstrap CI, {n_boot} resamples of the seeds of each variant, seed {seed}], "
            "p = Welch's two-sided t-test. An interval that includes 0: level; one that "
            "excludes 0: ahead (or behind). " + _few_seeds_text(fewest)
        )
    shown = {t for t, _ in summary} & (set(tasks) if tasks is not None else {t for t, _ in summary})
    refs = [r for r in reference if r["task"] in shown]
    if refs:
        text.append("\nPublished results beside these (not runs of this library; their budgets "
                    "are their sources'):\n\n| task | reference | eval return |\n|---|---|---|")  # fmt: skip
        order = order_tasks(shown)
        for r in sorted(refs, key=lambda r: order.index(r["task"])):
            value = f"{float(r['level']):.{precision}f}" if "level" in r else ", ".join(
                f"{float(v):.{precision}f} at {int(f)}" for f, v in zip(r["frames"], r["returns"]))  # fmt: skip
            text.append(f"| {r['task']} | {r['label']} | {value} |")
    return "\n".join(text) + "\n"


def results_csv(summary: Mapping[tuple[str, str], Mapping[str, Any]], path: str | Path) -> Path:
    """One line per (task, variant): seeds, commits and each metric's mean, std, values.

    Examples:
        >>> import tempfile
        >>> from torchrl_gruode.analysis.statistics import describe
        >>> cell = {m: describe([1.0, 3.0]) for m in ("auc", "last_k", "final")}
        >>> cell.update(seeds=[0, 1], commits=["c", "c"], resumed=[1], frames=[10, 10],
        ...             span=(0.0, 10.0), k=5)
        >>> path = results_csv({("T", "gru"): cell}, Path(tempfile.mkdtemp()) / "results.csv")
        >>> path.read_text().splitlines()[1]
        'T,gru,2,0 1,c c,1,10 10,2.0,1.4142135623730951,1.0 3.0,2.0,1.4142135623730951,1.0 3.0,2.0,1.4142135623730951,1.0 3.0'
    """
    path = Path(path)
    head = ["task", "variant", "n", "seeds", "commits", "resumed", "frames"]
    for m in METRICS:
        head += [f"{m}_mean", f"{m}_std", f"{m}_values"]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(head)
        for task, variant in _keys(summary, None, None):
            cell = summary[task, variant]
            row = [task, variant, len(cell["seeds"]), " ".join(map(str, cell["seeds"])),
                   " ".join(cell["commits"]), " ".join(map(str, cell["resumed"])),
                   " ".join(map(str, cell["frames"]))]  # fmt: skip
            for m in METRICS:
                row += [cell[m]["mean"], cell[m]["std"], " ".join(map(str, cell[m]["values"]))]
            writer.writerow(row)
    return path


def at_frames_table(
    table: Mapping[tuple[str, str], Mapping[str, Any]],
    *,
    names: Mapping[str, str] | None = None,
    precision: int = 1,
) -> str:
    """Markdown of :func:`~torchrl_gruode.analysis.statistics.returns_at_frames`.

    One row per (task, variant); a column per frame and one for the window, each
    ``mean ± std (seed values)``; std with ddof=1.

    Examples:
        >>> import numpy as np
        >>> from torchrl_gruode.analysis.statistics import returns_at_frames
        >>> runs = [{"task": "T", "variant": "gru", "seed": s, "final_frames": 3,
        ...          "frames": np.array([1, 2, 3]), "returns": np.array([1.0, 2.0, 3.0]) + s}
        ...         for s in (0, 1)]
        >>> print(at_frames_table(returns_at_frames(runs, [2], window=(2, 3))).splitlines()[2])
        | T | GRU | 0, 1 | 2.5 ± 0.7 (2.0, 3.0) | 3.0 ± 0.7 (2.5, 3.5) |
    """
    if not table:
        return "(no runs)"
    first = next(iter(table.values()))
    frames = list(first["at"])
    window = first["window"]
    heads = [f"at {f}" for f in frames]
    if window is not None:
        heads.append(f"mean of evals {window['range'][0]:g}-{window['range'][1]:g}")
    lines = ["| Task | Variant | Seeds | " + " | ".join(heads) + " |",
             "|---|---|---|" + "---:|" * len(heads)]  # fmt: skip

    def cell(stats):
        seeds = ", ".join(_fmt(v, precision) for v in stats["per_seed"])
        if stats["n"] == 0:
            return "-"
        spread = f" ± {_fmt(stats['std'], precision)}" if stats["n"] > 1 else ""
        return f"{_fmt(stats['mean'], precision)}{spread} ({seeds})"

    for task, variant in _keys(table, None, None):
        row = table[task, variant]
        cells = [cell(row["at"][f]) for f in frames]
        if row["window"] is not None:
            cells.append(cell(row["window"]))
        lines.append(f"| {task} | {variant_name(variant, names)} | "
                     f"{', '.join(map(str, row['seeds']))} | " + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines)


def at_frames_csv(table: Mapping[tuple[str, str], Mapping[str, Any]], path: str | Path) -> Path:
    """One line per (task, variant, frame or ``window``): mean, std, n, per-seed values.

    Examples:
        >>> import tempfile
        >>> import numpy as np
        >>> from torchrl_gruode.analysis.statistics import returns_at_frames
        >>> runs = [{"task": "T", "variant": "gru", "seed": 0, "final_frames": 2,
        ...          "frames": np.array([1, 2]), "returns": np.array([1.0, 2.0])}]
        >>> path = at_frames_csv(returns_at_frames(runs, [2]), Path(tempfile.mkdtemp()) / "a.csv")
        >>> path.read_text().splitlines()[1]
        'T,gru,2,2.0,nan,1,0,2.0'
    """
    path = Path(path)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["task", "variant", "frames", "mean", "std", "n", "seeds", "values"])
        for task, variant in _keys(table, None, None):
            row = table[task, variant]
            seeds = " ".join(map(str, row["seeds"]))
            items = [(str(fr), s) for fr, s in row["at"].items()]
            if row["window"] is not None:
                lo, hi = row["window"]["range"]
                items.append((f"{lo:g}-{hi:g}", row["window"]))
            for label, s in items:
                writer.writerow([task, variant, label, s["mean"], s["std"], s["n"], seeds,
                                 " ".join(map(str, s["per_seed"]))])  # fmt: skip
    return path


def latent_table(summaries: Sequence[Mapping[str, Any]], *, precision: int = 3) -> str:
    """Markdown of the latent probes of several runs (``recipes/latent.py``'s json): one row per
    (task, encoder) and features (the context ``z_t``, then each control), a column per probed
    quantity, each ``mean ± std`` (ddof=1) of the held-out R² over the runs (seeds).

    The controls are fit on the same held-out split of each run's own episodes; the
    memoryless-context control is the ``z_t`` row of an ``mlp`` run.

    Examples:
        >>> runs = [{"task": "Pendulum-P", "encoder": "gru", "seed": s, "test_episodes": list(range(21)),
        ...          "r2": {"theta_dot": 0.9 + s / 100},
        ...          "controls": {"o_t": {"theta_dot": 0.1}}} for s in (0, 1)]
        >>> print(latent_table(runs))
        Held-out R² of a linear (ridge) probe, mean ± std over the seeds (std with ddof=1; one seed: the value alone).
        <BLANKLINE>
        | Task | Encoder | Features | Seeds | Held-out episodes | angular velocity (`theta_dot`) |
        |---|---|---|---|---:|---:|
        | Pendulum-P | GRU | z_t | 0, 1 | 21, 21 | 0.905 ± 0.007 |
        | Pendulum-P | GRU | o_t | 0, 1 | 21, 21 | 0.100 ± 0.000 |
    """
    if not summaries:
        return "(no runs)"
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for s in summaries:
        groups.setdefault((str(s["task"]), str(s["encoder"])), []).append(s)
    from torchrl_gruode.analysis.probe import quantity_label

    quantities = list(dict.fromkeys(q for s in summaries for q in s["r2"]))
    header = " | ".join(f"{quantity_label(q)} (`{q}`)" if quantity_label(q) != q else q for q in quantities)
    lines = ["Held-out R² of a linear (ridge) probe, mean ± std over the seeds (std with ddof=1; one "
             "seed: the value alone).\n",
             "| Task | Encoder | Features | Seeds | Held-out episodes | " + header + " |",
             "|---|---|---|---|---:|" + "---:|" * len(quantities)]  # fmt: skip
    for (task, encoder), runs in groups.items():
        seeds = ", ".join(str(r["seed"]) for r in runs)
        held = ", ".join(str(len(r["test_episodes"])) for r in runs)  # episode indices
        controls = list(dict.fromkeys(c for r in runs for c in (r.get("controls") or {})))
        for features in ["z_t", *controls]:
            scores = [r["r2"] if features == "z_t" else (r.get("controls") or {}).get(features, {})
                      for r in runs]  # fmt: skip
            cells = []
            for q in quantities:
                values = [score[q] for score in scores if score.get(q) is not None]
                if not values:
                    cells.append("-")
                    continue
                d = describe(values)
                spread = f" ± {_fmt(d['std'], precision)}" if d["n"] > 1 else ""
                cells.append(_fmt(d["mean"], precision) + spread)
            lines.append(f"| {task} | {variant_name(encoder)} | {features} | {seeds} | {held} | "
                         + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines)
