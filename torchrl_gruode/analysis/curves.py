"""Figures: learning curves (one panel per task) and final-value bars, in stable colours and words.

* :func:`curves_figure`: one panel per task, in the paper's order (no empty panel);
  per variant, each seed's eval curve as a thin line, the mean over seeds as a thick
  one, and the pointwise bootstrap 95% CI of the mean as a band clipped to the task's
  return range (:func:`return_range`); optional reference points (a peer's published
  results: frames and returns, drawn as markers with a legend entry).
* :func:`bars_figure`: a metric's mean ± std (ddof=1) per variant per task, seeds as dots
  (the paper's Figure 6 for the irregular tasks).

Every variant has one colour in every figure (:data:`PALETTE`, keyed by the variant's
name) and is labelled in words (:func:`variant_name`). Figures are
``matplotlib.figure.Figure`` objects built without pyplot (no global backend state);
:func:`save_figure` writes PNG and PDF.

Examples:
    >>> import tempfile
    >>> runs = [{"task": "Pendulum-V", "variant": "gru", "seed": s, "final_frames": 20,
    ...          "frames": np.array([0, 10, 20]), "returns": np.array([-1500.0, -900.0, -400.0 + s])}
    ...         for s in range(3)]
    >>> fig = curves_figure(runs)
    >>> [ax.get_title() for ax in fig.axes[:1]], variant_name("gru")
    (['Pendulum-V'], 'GRU')
    >>> [p.suffix for p in save_figure(fig, tempfile.mkdtemp(), "curves")]
    ['.png', '.pdf']
"""

from __future__ import annotations

import math
import warnings
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_gruode.analysis.runs import group_runs, order_tasks, order_variants
from torchrl_gruode.analysis.statistics import align_curves, bootstrap_band

__all__ = [
    "PALETTE",
    "RETURN_RANGES",
    "VARIANT_NAMES",
    "bars_figure",
    "curves_figure",
    "FIGURE_FORMATS",
    "check_formats",
    "save_figure",
    "return_range",
    "variant_color",
    "variant_name",
]

#: One colour per variant, the same in every figure.
PALETTE: dict[str, str] = {
    "gruode": "#1f77b4",  # blue
    "gruode+dt": "#637939",  # dark olive: GRU-ODE integrating the observed interval
    "gru": "#ff7f0e",  # orange
    "gru+dt": "#d62728",  # red
    "lstm": "#2ca02c",  # green
    "lstm+dt": "#bcbd22",  # olive
    "mlp": "#7f7f7f",  # grey
    "framestack": "#8c564b",  # brown
    "oracle": "#000000",
    "gruode-td3": "#9467bd",  # purple
    "gru-td3": "#e377c2",  # pink
    "lstm-td3": "#74c476",  # light green
    "peer_lstm-td3": "#393b79",  # indigo: pomdp-baselines' own LSTM-TD3, run here
    "mlp-td3": "#c7c7c7",
    # the paper's baselines (their algorithm on the encoder they read, or their own)
    "pearl": "#d6616b",  # rose
    "gru-varibad": "#843c39",  # dark red
    "gru-varibad_ppo": "#e6550d",  # dark orange
    "gru-rl2": "#31a354",  # dark green
    "gruode-rl2": "#3182bd",  # mid blue
    "vrm": "#7b4173",  # plum
    "vrm+dt": "#ce6dbd",  # orchid
    "gru-slac": "#8c6d31",  # ochre
    "gru+dt-slac": "#bd9e39",  # light ochre
}
#: Colours for variants :data:`PALETTE` does not name (picked by a hash of the name).
_SPARE = (
    "#393b79", "#e6550d", "#31a354", "#843c39", "#7b4173", "#3182bd", "#8c6d31", "#17becf",
    "#636363", "#d6616b", "#ce6dbd", "#6baed6", "#fd8d3c", "#9edae5",
)  # fmt: skip

#: Encoders and algorithms in words.
VARIANT_NAMES: dict[str, str] = {
    "gruode": "GRU-ODE",
    "gru": "GRU",
    "lstm": "LSTM",
    "mlp": "memoryless MLP",
    "framestack": "frame stack",
    "oracle": "oracle (full state)",
    "sac": "SAC",
    "td3": "TD3",
    "pearl": "PEARL",
    "varibad": "VariBAD (off-policy)",
    "varibad_ppo": "VariBAD (on-policy)",
    "rl2": "RL2",
    "vrm": "VRM",
    "slac": "SLAC",
}

#: ``(lowest, highest)`` return per step of each system, for :func:`return_range`:
#: Pendulum-v1's reward is -(theta^2 + 0.1 theta_dot^2 + 0.001 u^2) with |theta| <= pi,
#: |theta_dot| <= 8, |u| <= 2; the continuous cart-pole's is +1 per step.
RETURN_RANGES: dict[str, tuple[float, float]] = {
    "Pendulum": (-(math.pi**2 + 0.1 * 8.0**2 + 0.001 * 2.0**2), 0.0),
    "CartPole": (0.0, 1.0),
}
_MAX_STEPS = {"Pendulum": 200, "CartPole": 1000}


def return_range(task: str) -> tuple[float, float] | None:
    """The range an episode's return can take on ``task``, or None when not known.

    Per-step reward bounds (:data:`RETURN_RANGES`) times the episode length (Pendulum
    200 steps, CartPole 1000). On an ``-irregular`` task the surrogate reward
    ``r * dt / delta`` with ``dt <= 2 delta`` doubles the bounds.

    Examples:
        >>> return_range("CartPole-V"), return_range("CartPole-P-irregular")
        ((0.0, 1000.0), (0.0, 2000.0))
        >>> round(return_range("Pendulum-P")[0], 2), return_range("HopperBLT-V")
        (-3254.72, None)
    """
    base = task.removesuffix("-irregular")
    system = base.split("-")[0]
    if system not in RETURN_RANGES:
        return None
    lo, hi = RETURN_RANGES[system]
    scale = _MAX_STEPS[system] * (2.0 if task.endswith("-irregular") else 1.0)
    return lo * scale, hi * scale


def variant_name(variant: str, names: Mapping[str, str] | None = None) -> str:
    """A variant's label in words: ``gruode`` -> ``GRU-ODE``, ``gru+dt`` -> ``GRU, dt as input``.

    ``names`` maps raw variants to words first (``conf/plot.yaml``'s ``names``). The rule:
    the encoder in words; ``+dt``: ``, observed dt`` for GRU-ODE (it integrates over the
    interval), ``, dt as input`` otherwise; ``-<algo>``: ``, <ALGO>``; a ``key=value``
    suffix: the key's last part in words, booleans as on/off
    (``encoder.target_encoders=False`` -> ``target encoders off``).

    Examples:
        >>> [variant_name(v) for v in ("gruode", "gruode+dt", "gru+dt", "mlp", "lstm-td3")]
        ['GRU-ODE', 'GRU-ODE, observed dt', 'GRU, dt as input', 'memoryless MLP', 'LSTM, TD3']
        >>> variant_name("gruode encoder.target_encoders=False")
        'GRU-ODE, target encoders off'
        >>> [variant_name(v) for v in ("pearl", "gru-varibad", "gru-rl2", "vrm+dt")]
        ['PEARL', 'GRU, VariBAD (off-policy)', 'GRU, RL2', 'VRM, dt as input']
        >>> variant_name("gru", {"gru": "my GRU"})
        'my GRU'
    """
    if names and variant in names:
        return str(names[variant])
    head, *keys = variant.split(" ")
    head, _, algo = head.partition("-")
    encoder, plus_dt = head.removesuffix("+dt"), head.endswith("+dt")
    words = VARIANT_NAMES.get(encoder, encoder)
    if plus_dt:
        words += ", observed dt" if encoder == "gruode" else ", dt as input"
    if algo:
        words += ", " + VARIANT_NAMES.get(algo, algo)
    for item in keys:
        key, _, value = item.partition("=")
        value = {"True": "on", "False": "off"}.get(value, value)
        words += f", {key.split('.')[-1].replace('_', ' ')} {value}"
    return words


def variant_color(variant: str, taken: Sequence[str] = ()) -> str:
    """The colour of ``variant``: :data:`PALETTE`'s, else a spare picked by a hash of the name.

    A spare colour already ``taken`` by another variant of the figure moves to the next.

    Examples:
        >>> variant_color("gruode"), variant_color("gru")
        ('#1f77b4', '#ff7f0e')
        >>> variant_color("something") == variant_color("something")
        True
    """
    if variant in PALETTE:
        return PALETTE[variant]
    start = zlib.crc32(variant.encode()) % len(_SPARE)
    for i in range(len(_SPARE)):
        color = _SPARE[(start + i) % len(_SPARE)]
        if color not in taken:
            return color
    return _SPARE[start]


def _drawn(keys, tasks: Sequence[str] | None, variants: Sequence[str] | None) -> tuple[list[str], list[str]]:
    """The tasks and variants a figure draws of ``keys`` (``(task, variant)`` pairs): all of them
    in the figures' order, or those asked for that some key has (a campaign's config names
    every arm while its runs are still coming in: no empty panel or legend entry)."""
    tasks = order_tasks({t for t, _ in keys}, tasks) if tasks is None else [
        t for t in tasks if any(k[0] == t for k in keys)
    ]  # fmt: skip
    variants = order_variants({v for _, v in keys}, variants) if variants is None else [
        v for v in variants if any(k[1] == v for k in keys)
    ]  # fmt: skip
    return tasks, variants


def _colors(variants: Sequence[str]) -> dict[str, str]:
    """Each variant's colour in one figure: its own (:data:`PALETTE`); a variant with config
    keys (``gruode loss.target_encoders=False``) takes its encoder's colour when no other
    variant of the figure has it, else a spare one."""
    colors: dict[str, str] = {}
    for v in variants:
        base = v.split(" ")[0]
        if v not in PALETTE and base in PALETTE and PALETTE[base] not in colors.values() and base not in variants:
            colors[v] = PALETTE[base]
        else:
            colors[v] = variant_color(v, taken=[*PALETTE.values(), *colors.values()])
    return colors


def _grid(n: int) -> tuple[int, int]:
    if n <= 4:
        return 1, n
    for cols in (4, 3):
        if n % cols == 0:
            return n // cols, cols
    return -(-n // 4), 4


def _new_figure(width: float, height: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height))


def curves_figure(
    runs: Sequence[dict[str, Any]],
    *,
    tasks: Sequence[str] | None = None,
    variants: Sequence[str] | None = None,
    names: Mapping[str, str] | None = None,
    reference: Sequence[Mapping[str, Any]] = (),
    clip: Mapping[str, tuple[float, float]] | None = None,
    level: float = 0.95,
    seed: int = 0,
    seed_lines: bool = True,
):
    """Eval return against frames: one panel per task, per variant seeds + mean + bootstrap band.

    Args:
        runs: :func:`~torchrl_gruode.analysis.runs.load_runs` output.

    Keyword Args:
        tasks, variants: which to draw and in which order (default: all, in the paper's
            order; :func:`~torchrl_gruode.analysis.runs.order_tasks`).
        names: raw variant -> words, over :func:`variant_name`'s rule.
        reference: published results, each ``{"task", "label"}`` with either
            ``"frames"`` and ``"returns"`` (points, drawn as markers) or ``"level"`` (one
            return at an unstated budget, e.g. a paper's Oracle: a dashed horizontal line);
            optional ``"marker"``, ``"color"``. A reference whose task has no panel is left
            out with a warning.
        clip: task -> ``(lo, hi)``, over :func:`return_range` (the band is clipped to it).
        level, seed: the band's confidence level and its bootstrap seed.
        seed_lines: draw each seed's curve as a thin line.

    Returns:
        A ``matplotlib.figure.Figure`` with exactly one axes per task.

    Examples:
        >>> runs = [{"task": t, "variant": "mlp", "seed": 0, "final_frames": 10,
        ...          "frames": np.array([0, 10]), "returns": np.array([1.0, 2.0])}
        ...         for t in ("CartPole-V", "Pendulum-P")]
        >>> fig = curves_figure(runs, reference=[{"task": "CartPole-V", "frames": [5],
        ...                                      "returns": [3.0], "label": "peer"}])
        >>> [ax.get_title() for ax in fig.axes]
        ['Pendulum-P', 'CartPole-V']
        >>> fig = curves_figure(runs, reference=[{"task": "CartPole-V", "level": 500.0, "label": "Oracle"}])
        >>> fig.axes[1].lines[-1].get_ydata()
        [500.0, 500.0]
    """
    groups = group_runs(runs)
    tasks, variants = _drawn(groups, tasks, variants)
    if not tasks:
        raise ValueError("no runs to draw")
    for ref in reference:
        if ref["task"] not in tasks:
            warnings.warn(f"reference {ref.get('label')!r}: no panel for task {ref['task']!r}; "
                          f"the tasks drawn are {tasks}", stacklevel=2)  # fmt: skip
    colors = _colors(variants)
    nrows, ncols = _grid(len(tasks))
    # the legend below the panels, at most one column per panel column (long labels would
    # widen a figure of one panel past it), and the height it takes added to the figure's
    n_labels = len(variants) + len({r["label"] for r in reference if r["task"] in tasks})
    legend_cols = max(1, min(n_labels, ncols, 4))
    legend_h = 0.2 * -(-n_labels // legend_cols) + 0.15
    fig = _new_figure(4.2 * ncols, 3.3 * nrows + 0.3 + legend_h)
    handles: dict[str, Any] = {}
    for i, task in enumerate(tasks):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        bounds = (clip or {}).get(task) or return_range(task)
        for variant in variants:
            members = groups.get((task, variant))
            if not members:
                continue
            color = colors[variant]
            if seed_lines:
                for r in members:
                    ax.plot(r["frames"], r["returns"], color=color, lw=0.6, alpha=0.35)
            grid, values = align_curves(members)
            mean = values.mean(0)
            (line,) = ax.plot(grid, mean, color=color, lw=1.8)
            if len(members) > 1:
                lo, hi = bootstrap_band(values, level=level, seed=seed, clip=bounds)
                ax.fill_between(grid, lo, hi, color=color, alpha=0.2, lw=0)
            handles.setdefault(variant, line)
        for ref in reference:
            if ref["task"] != task:
                continue
            if "level" in ref:  # a return at an unstated budget: the whole panel's width
                points = ax.axhline(float(ref["level"]), ls="--", lw=1.2, color=ref.get("color", "k"), zorder=4)
            else:
                (points,) = ax.plot(
                    ref["frames"], ref["returns"], ls="none", marker=ref.get("marker", "D"),
                    color=ref.get("color", "k"), ms=6, zorder=5,
                )  # fmt: skip
            handles.setdefault("ref:" + str(ref["label"]), points)
        ax.set_title(task)
        ax.set_xlabel("frames")
        ax.set_ylabel("eval return")
        ax.grid(alpha=0.3)
    counts = {v: sorted({len(m) for (_, vv), m in groups.items() if vv == v}) for v in variants}
    labels = [
        f"{variant_name(k, names)} ({'/'.join(map(str, counts[k]))} seed"
        f"{'' if counts[k] == [1] else 's'})" if not k.startswith("ref:") else k[4:]
        for k in handles
    ]  # fmt: skip
    fig.legend(list(handles.values()), labels, loc="lower center", ncol=legend_cols,
               fontsize=8, frameon=False)  # fmt: skip
    band = f"{round(level * 100)}% bootstrap CI of the mean" if len(runs) > 1 else ""
    fig.suptitle(f"mean over seeds (thick), seeds (thin), {band}".rstrip(", "), fontsize=9)
    _fit_legend(fig, legend_h)
    return fig


def _fit_legend(fig, legend_h: float) -> None:
    """Widen ``fig`` to its legend where the labels are longer than the panels are wide,
    then lay the panels out above the legend's ``legend_h`` inches."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    renderer = FigureCanvasAgg(fig).get_renderer()
    width, height = fig.get_size_inches()
    needed = fig.legends[0].get_window_extent(renderer).width / fig.dpi + 0.3
    if needed > width:
        fig.set_size_inches(needed, height)
    fig.tight_layout(rect=(0, legend_h / height, 1, 1 - 0.3 / height))


def bars_figure(
    summary: Mapping[tuple[str, str], Mapping[str, Any]],
    *,
    metric: str = "final",
    tasks: Sequence[str] | None = None,
    variants: Sequence[str] | None = None,
    names: Mapping[str, str] | None = None,
    ylabel: str | None = None,
):
    """A metric's mean ± std (ddof=1) per variant, one panel per task, each seed a dot.

    Args:
        summary: :func:`~torchrl_gruode.analysis.statistics.summarize` output.

    Keyword Args:
        metric: ``"final"``, ``"last_k"`` or ``"auc"``.
        tasks, variants, names: as :func:`curves_figure`.
        ylabel: the y label (default: the metric in words).

    Examples:
        >>> from torchrl_gruode.analysis.statistics import describe
        >>> s = {("Pendulum-V-irregular", "gru"): {"final": describe([-900.0, -850.0])}}
        >>> fig = bars_figure(s)
        >>> len(fig.axes), fig.axes[0].get_ylabel()
        (1, 'final evaluation (mean ± std, ddof=1)')
        >>> len(bars_figure(s, tasks=["Pendulum-P-irregular", "Pendulum-V-irregular"]).axes)  # no empty panel
        1
    """
    from torchrl_gruode.analysis.statistics import METRICS

    if metric not in METRICS:
        raise ValueError(f"metric must be one of {list(METRICS)}, got metric={metric!r}")
    tasks, variants = _drawn(summary, tasks, variants)
    if not tasks:
        raise ValueError("no run of the tasks asked for: nothing to draw")
    colors = _colors(variants)
    fig = _new_figure(max(3.0, 0.9 + 0.75 * max(len(variants), 1)) * len(tasks), 3.8)
    handles: dict[str, Any] = {}
    for i, task in enumerate(tasks):
        ax = fig.add_subplot(1, len(tasks), i + 1)
        drawn = [v for v in variants if (task, v) in summary]
        for j, variant in enumerate(drawn):
            stats = summary[task, variant][metric]
            std = stats["std"] if stats["n"] > 1 else 0.0
            bar = ax.bar(j, stats["mean"], 0.8, yerr=std, capsize=3, color=colors[variant])
            ax.scatter(np.full(stats["n"], j), stats["values"], s=9, color="k", zorder=3)
            handles.setdefault(variant, bar)
        ax.set_xticks([])
        ax.set_title(task)
        if i == 0:
            ax.set_ylabel(ylabel or f"{METRICS[metric]} (mean ± std, ddof=1)")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.grid(axis="y", alpha=0.3)
    fig.legend(
        list(handles.values()),
        [variant_name(v, names) for v in handles],
        loc="lower center",
        ncol=min(len(handles), 4),
        fontsize=8,
        frameon=False,
    )
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return fig


#: The figure formats :func:`save_figure` writes (``formats=``): matplotlib's names.
FIGURE_FORMATS = ("png", "pdf", "svg")


def check_formats(formats: Sequence[str]) -> list[str]:
    """``formats`` as a list, if it names one or more of :data:`FIGURE_FORMATS`.

    Examples:
        >>> check_formats(("png",))
        ['png']
        >>> check_formats([])
        Traceback (most recent call last):
        ...
        ValueError: formats must name some of ('png', 'pdf', 'svg'), got formats=[]
    """
    formats = list(formats)
    if not formats or any(f not in FIGURE_FORMATS for f in formats):
        raise ValueError(f"formats must name some of {FIGURE_FORMATS}, got formats={formats}")
    return formats


def save_figure(
    fig, out_dir: str | Path, stem: str, *, dpi: int = 150, formats: Sequence[str] = ("png", "pdf")
) -> list[Path]:
    """Write ``fig`` as ``<out_dir>/<stem>.<format>`` for each of ``formats``; returns the paths.

    Examples:
        >>> import tempfile
        >>> fig = _new_figure(2, 2); _ = fig.add_subplot(1, 1, 1)
        >>> [p.name for p in save_figure(fig, tempfile.mkdtemp(), "x")]
        ['x.png', 'x.pdf']
        >>> save_figure(fig, tempfile.mkdtemp(), "x", formats=["jpg"])
        Traceback (most recent call last):
        ...
        ValueError: formats must name some of ('png', 'pdf', 'svg'), got formats=['jpg']
    """
    formats = check_formats(formats)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{stem}.{f}" for f in formats]
    for path in paths:
        fig.savefig(path, dpi=dpi, bbox_inches="tight", metadata=_metadata(path))
    return paths


def _metadata(path: Path) -> dict[str, Any]:
    # no creation date in the files, so that regenerating unchanged figures changes no byte
    if path.suffix == ".svg":
        return {"Date": None}
    return {"Software": None} if path.suffix == ".png" else {"CreationDate": None}
