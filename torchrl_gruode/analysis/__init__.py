"""Analysis of training runs: discovery, statistics, tables, figures, latent probes, UMAP.

One concept per module:

* :mod:`~torchrl_gruode.analysis.runs`: find run folders, read their eval curves,
  configs and commits, group them by task and variant;
* :mod:`~torchrl_gruode.analysis.statistics`: per-run AUC / last-k / final, mean ± std
  (ddof=1) over seeds, bootstrap CIs, Welch's t-test, returns at given frames;
* :mod:`~torchrl_gruode.analysis.tables`: results.md / results.csv from the statistics;
* :mod:`~torchrl_gruode.analysis.curves`: learning curves and bars, stable colours, words;
* :mod:`~torchrl_gruode.analysis.probe`: ridge probes of hidden state, with controls;
* :mod:`~torchrl_gruode.analysis.embedding`: UMAP / PCA projections, the latent figure;
* :mod:`~torchrl_gruode.analysis.rollouts`: record contexts along episodes (needs torch;
  imported on first use of :func:`collect`).

Examples:
    >>> import tempfile
    >>> from pathlib import Path
    >>> from torchrl_gruode.analysis import load_runs, summarize, write_fake_run
    >>> root = Path(tempfile.mkdtemp())
    >>> for seed, last in enumerate([-300.0, -200.0]):
    ...     _ = write_fake_run(root / f"s{seed}", task="Pendulum-V", encoder="gruode", seed=seed,
    ...                        frames=[1000, 2000], returns=[-1500.0, last])
    >>> cell = summarize(load_runs(root), k=1)["Pendulum-V", "gruode"]
    >>> cell["final"]["mean"], round(cell["final"]["std"], 2), cell["auc"]["mean"]
    (-250.0, 70.71, -875.0)
"""

from __future__ import annotations

from typing import Any

from torchrl_gruode.analysis.curves import (
    FIGURE_FORMATS,
    PALETTE,
    bars_figure,
    check_formats,
    curves_figure,
    return_range,
    save_figure,
    variant_color,
    variant_name,
)
from torchrl_gruode.analysis.embedding import latent_figure, project, subsample
from torchrl_gruode.analysis.probe import (
    control_features,
    hidden_names,
    hidden_values,
    probe,
    probe_features,
    probe_rollouts,
    quantity_label,
    r2_score,
    ridge_fit,
    ridge_predict,
    split_episodes,
)
from torchrl_gruode.analysis.runs import (
    check_label_keys,
    find_runs,
    group_runs,
    load_run,
    load_runs,
    order_tasks,
    order_variants,
    read_scalar_csv,
    run_commit,
    select_runs,
    task_label,
    variant_label,
    write_fake_run,
)
from torchrl_gruode.analysis.statistics import (
    METRICS,
    align_curves,
    at_frames_summary,
    bootstrap_band,
    bootstrap_diff_ci,
    compare,
    describe,
    last_k_mean,
    normalised_auc,
    returns_at_frames,
    run_metrics,
    summarize,
    welch_t_test,
)
from torchrl_gruode.analysis.tables import (
    at_frames_csv,
    at_frames_table,
    comparison_table,
    comparisons,
    comparisons_csv,
    latent_table,
    results_csv,
    results_markdown,
    results_table,
)

__all__ = [
    "METRICS",
    "PALETTE",
    "align_curves",
    "at_frames_summary",
    "at_frames_csv",
    "at_frames_table",
    "bars_figure",
    "bootstrap_band",
    "bootstrap_diff_ci",
    "collect",
    "compare",
    "comparison_table",
    "comparisons",
    "comparisons_csv",
    "control_features",
    "latent_table",
    "curves_figure",
    "describe",
    "check_label_keys",
    "find_runs",
    "group_runs",
    "hidden_names",
    "hidden_values",
    "last_k_mean",
    "latent_figure",
    "load_run",
    "load_runs",
    "normalised_auc",
    "order_tasks",
    "order_variants",
    "probe",
    "probe_features",
    "probe_rollouts",
    "quantity_label",
    "project",
    "r2_score",
    "read_scalar_csv",
    "results_csv",
    "results_markdown",
    "results_table",
    "return_range",
    "returns_at_frames",
    "ridge_fit",
    "ridge_predict",
    "run_commit",
    "run_metrics",
    "select_runs",
    "save_figure",
    "check_formats",
    "FIGURE_FORMATS",
    "split_episodes",
    "subsample",
    "summarize",
    "task_label",
    "variant_color",
    "variant_label",
    "variant_name",
    "welch_t_test",
    "write_fake_run",
]


def __getattr__(name: str) -> Any:
    if name == "collect":
        from torchrl_gruode.analysis.rollouts import collect

        return collect
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
