"""Learning curves, final-return tables and bar charts from the CSV logs of training runs.

    python recipes/plot.py runs=multirun/20260101-120000 out_dir=docs/results/classic
    python recipes/plot.py runs=[multirun/a,multirun/b] mode=bars out_dir=docs/results/irregular
    python recipes/plot.py 'runs="multirun/x/encoder=gru,seed=1"'   # a path with = or , is quoted

``runs`` is one folder or a list of folders: run folders, multirun folders, or
anything above them; every folder below them holding a ``run_info.json`` is a run
(see ``conf/plot.yaml`` for every option). Nothing but files is read: each run's
``logs/scalars/eval/return.csv`` (TorchRL's CSV logger, lines ``frames,return``;
``summary.json``'s history when there is no CSV) and its ``run_info.json`` for the
config.

How runs are grouped (the rules are :func:`task_label` and :func:`variant_label`):

* task: ``config.env.name``, with ``-irregular`` appended when the env options set
  ``dt_sampling`` (so ``env=Pendulum-P-irregular`` is the task ``Pendulum-P-irregular``);
* variant: ``config.encoder.name``, with ``+dt`` appended when the encoder reads the
  env's interval (``encoder.use_env_dt`` true, or ``d`` in ``encoder.inputs``), then
  ``key=value`` for every dotted config key listed in ``label_keys``;
* the runs of one (task, variant) are its seeds.

Outputs in ``out_dir``:

* ``mode=curves``: ``curves.png`` / ``curves.pdf``, one panel per task, eval return
  against frames, one line per variant, the mean over seeds with a band of one
  standard deviation (seeds are interpolated on the union of their eval frames,
  over the frames all of them reached);
* ``mode=bars``: ``bars.png`` / ``bars.pdf``, the final returns per variant per task
  (the paper's Figure 6): bar = mean over seeds, error bar = std, dots = seeds;
* both: ``results.md`` (printed too) and ``results.csv``, the final return of each
  (task, variant): mean ± std over seeds of each run's last evaluation, laid out like
  the paper's Table 6 (rows tasks, columns variants). Std is the population std
  (``ddof=0``), the same as the training recipe's ``eval/return_std``.
"""

from __future__ import annotations

import csv
import json
import sys
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import hydra
import matplotlib
import numpy as np
from omegaconf import DictConfig, OmegaConf

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

#: Variant order of the tables and legends (then any other label, alphabetically).
PREFERRED_ORDER = ("gruode", "gru", "lstm", "mlp", "framestack", "oracle")
RETURN_CSV = Path("logs", "scalars", "eval", "return.csv")


# --------------------------------------------------------------------------- reading runs
def find_runs(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    """Every run folder (a folder holding ``run_info.json``) at or below ``paths``, sorted.

    Examples:
        >>> import tempfile
        >>> root = Path(tempfile.mkdtemp())
        >>> for name in ("encoder=gru,seed=0", "encoder=gru,seed=1"):
        ...     (root / name).mkdir(); _ = (root / name / "run_info.json").write_text("{}")
        >>> [p.name for p in find_runs(root)]
        ['encoder=gru,seed=0', 'encoder=gru,seed=1']
    """
    if isinstance(paths, str | Path):
        paths = [paths]
    runs = set()
    for path in paths:
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no such run or multirun folder: {path}")
        if (path / "run_info.json").is_file():
            runs.add(path.resolve())
        runs.update(p.parent.resolve() for p in path.rglob("run_info.json"))
    return sorted(runs)


def read_scalar_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, values)`` of a TorchRL CSV-logger file (lines ``step,value``), sorted by step.

    A step logged twice (a resumed run logs again what followed its last
    checkpoint) keeps its last value.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "return.csv"
        >>> _ = path.write_text("200,-1000.0\\n400,-900.0\\n400,-800.0\\n")
        >>> steps, values = read_scalar_csv(path)
        >>> steps.tolist(), values.tolist()
        ([200, 400], [-1000.0, -800.0])
    """
    points: dict[int, float] = {}
    with open(path, newline="") as f:
        for row in csv.reader(f):
            if len(row) >= 2 and row[0].strip():
                points[int(float(row[0]))] = float(row[1])
    steps = np.array(sorted(points), dtype=np.int64)
    return steps, np.array([points[s] for s in steps], dtype=np.float64)


def _get(config: dict, dotted: str, default: Any = None) -> Any:
    node: Any = config
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return node


def task_label(config: dict) -> str:
    """The task a run belongs to: ``env.name``, plus ``-irregular`` when ``dt_sampling`` is set.

    Examples:
        >>> task_label({"env": {"name": "Pendulum-P", "options": {}}})
        'Pendulum-P'
        >>> task_label({"env": {"name": "Pendulum-P", "options": {"dt_sampling": "uniform"}}})
        'Pendulum-P-irregular'
    """
    name = str(_get(config, "env.name"))
    if _get(config, "env.options.dt_sampling") is not None:
        name += "-irregular"
    return name


def variant_label(config: dict, label_keys: Sequence[str] = ()) -> str:
    """The variant (curve, column, bar) a run belongs to.

    ``encoder.name``; ``+dt`` when the encoder reads the env's interval
    (``encoder.use_env_dt`` true or ``"d"`` in ``encoder.inputs``); then
    `` key=value`` for each dotted key of ``label_keys``.

    Examples:
        >>> cfg = {"encoder": {"name": "gru", "inputs": "oard", "use_env_dt": False},
        ...        "algo": {"name": "td3"}}
        >>> variant_label(cfg)
        'gru+dt'
        >>> variant_label(cfg, ["algo.name"])
        'gru+dt algo.name=td3'
        >>> variant_label({"encoder": {"name": "gruode", "inputs": "oar", "use_env_dt": False}})
        'gruode'
    """
    enc = _get(config, "encoder", {}) or {}
    label = str(enc.get("name"))
    if enc.get("use_env_dt") or "d" in str(enc.get("inputs", "")):
        label += "+dt"
    for key in label_keys:
        label += f" {key}={_get(config, key)}"
    return label


def load_run(run_dir: str | Path, label_keys: Sequence[str] = ()) -> dict[str, Any] | None:
    """One run's eval curve and labels, or None (with a warning) when it has no eval yet.

    Returns a dict with ``path``, ``task``, ``label``, ``seed``, ``frames`` and
    ``returns`` (the eval curve, arrays), ``final_frames`` and ``final_return``
    (its last evaluation).

    Examples:
        >>> import tempfile
        >>> run = Path(tempfile.mkdtemp())
        >>> cfg = {"seed": 3, "env": {"name": "Pendulum-V", "options": {}},
        ...        "encoder": {"name": "gruode", "inputs": "oar", "use_env_dt": False}}
        >>> _ = (run / "run_info.json").write_text(json.dumps({"config": cfg}))
        >>> (run / RETURN_CSV).parent.mkdir(parents=True)
        >>> _ = (run / RETURN_CSV).write_text("200,-1200.5\\n400,-900.25\\n")
        >>> r = load_run(run)
        >>> r["task"], r["label"], r["seed"], r["final_frames"], r["final_return"]
        ('Pendulum-V', 'gruode', 3, 400, -900.25)
    """
    run_dir = Path(run_dir)
    config = json.loads((run_dir / "run_info.json").read_text()).get("config", {})
    csv_path = run_dir / RETURN_CSV
    if csv_path.is_file():
        frames, returns = read_scalar_csv(csv_path)
    elif (run_dir / "summary.json").is_file():
        history = json.loads((run_dir / "summary.json").read_text())["history"]["eval"]
        frames = np.array([h["frames"] for h in history], dtype=np.int64)
        returns = np.array([h["mean"] for h in history], dtype=np.float64)
    else:
        frames = returns = np.array([])
    if len(frames) == 0:
        warnings.warn(f"{run_dir}: no evaluation logged yet, skipped", stacklevel=2)
        return None
    return {
        "path": run_dir,
        "task": task_label(config),
        "label": variant_label(config, label_keys),
        "seed": config.get("seed"),
        "frames": frames,
        "returns": returns,
        "final_frames": int(frames[-1]),
        "final_return": float(returns[-1]),
    }


def load_runs(paths, label_keys: Sequence[str] = ()) -> list[dict[str, Any]]:
    """:func:`load_run` of every run found by :func:`find_runs` (runs without eval left out).

    Examples:
        >>> import tempfile
        >>> load_runs(tempfile.mkdtemp())
        []
    """
    runs = [load_run(p, label_keys) for p in find_runs(paths)]
    return [r for r in runs if r is not None]


# --------------------------------------------------------------------------- aggregation
def order_labels(labels: Iterable[str], preferred: Sequence[str] | None = None) -> list[str]:
    """Distinct labels: those of ``preferred`` first in its order, then by :data:`PREFERRED_ORDER`.

    Labels are ranked by their encoder name (the part before ``+`` or a space),
    then alphabetically.

    Examples:
        >>> order_labels(["mlp", "gru+dt", "gru", "gruode+dt", "sth"])
        ['gruode+dt', 'gru', 'gru+dt', 'mlp', 'sth']
        >>> order_labels(["mlp", "gru"], preferred=["mlp"])
        ['mlp', 'gru']
    """
    labels = set(labels)
    head = [lab for lab in (preferred or []) if lab in labels]

    def rank(label: str) -> tuple[int, str]:
        base = label.split("+")[0].split(" ")[0]
        idx = PREFERRED_ORDER.index(base) if base in PREFERRED_ORDER else len(PREFERRED_ORDER)
        return idx, label

    return head + sorted(labels - set(head), key=rank)


def group_runs(runs: Iterable[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """Runs by ``(task, label)``; warns when a group holds one seed twice or mixed budgets.

    Examples:
        >>> runs = [{"task": "T", "label": "gru", "seed": s, "final_frames": 10} for s in (0, 1)]
        >>> {k: len(v) for k, v in group_runs(runs).items()}
        {('T', 'gru'): 2}
    """
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for run in runs:
        groups.setdefault((run["task"], run["label"]), []).append(run)
    for (task, label), members in groups.items():
        seeds = [r["seed"] for r in members]
        if len(set(seeds)) < len(seeds):
            warnings.warn(
                f"{task} / {label}: seeds {seeds} repeat; the runs differ in something the "
                "label does not show (add it with label_keys=[...]) or a run is duplicated",
                stacklevel=2,
            )
        budgets = sorted({r["final_frames"] for r in members})
        if len(budgets) > 1:
            warnings.warn(
                f"{task} / {label}: runs end at different frames {budgets}; "
                "the final returns mix budgets (a run still going?)",
                stacklevel=2,
            )
    return groups


def mean_curve(runs: Sequence[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(frames, mean, std)`` over the runs' eval curves.

    The grid is the union of their eval frames within the range every run covers;
    each run is linearly interpolated on it (exact where the runs share frames).

    Examples:
        >>> a = {"frames": np.array([0, 10, 20]), "returns": np.array([0.0, 2.0, 4.0])}
        >>> b = {"frames": np.array([0, 10]), "returns": np.array([2.0, 4.0])}
        >>> x, m, s = mean_curve([a, b])
        >>> x.tolist(), m.tolist(), s.tolist()
        ([0, 10], [1.0, 3.0], [1.0, 1.0])
    """
    lo = max(int(r["frames"][0]) for r in runs)
    hi = min(int(r["frames"][-1]) for r in runs)
    grid = np.unique(np.concatenate([r["frames"] for r in runs]))
    grid = grid[(grid >= lo) & (grid <= hi)]
    values = np.stack([np.interp(grid, r["frames"], r["returns"]) for r in runs])
    return grid, values.mean(0), values.std(0)


def final_returns(runs: Iterable[dict[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """Per ``(task, label)``: ``mean``, ``std`` (ddof 0), ``n``, and the per-seed ``values``.

    Examples:
        >>> runs = [{"task": "T", "label": "gru", "seed": s, "final_frames": 10,
        ...          "final_return": v} for s, v in enumerate([1.0, 3.0])]
        >>> final_returns(runs)[("T", "gru")]
        {'mean': 2.0, 'std': 1.0, 'n': 2, 'values': [1.0, 3.0], 'seeds': [0, 1], 'frames': [10, 10]}
    """
    table = {}
    for key, members in group_runs(runs).items():
        members = sorted(members, key=lambda r: str(r["seed"]))
        values = np.array([r["final_return"] for r in members])
        table[key] = {
            "mean": float(values.mean()),
            "std": float(values.std()),
            "n": len(values),
            "values": values.tolist(),
            "seeds": [r["seed"] for r in members],
            "frames": [r["final_frames"] for r in members],
        }
    return table


# --------------------------------------------------------------------------- tables
def markdown_table(
    table: dict[tuple[str, str], dict[str, Any]],
    tasks: Sequence[str],
    labels: Sequence[str],
    *,
    precision: int = 1,
    bold_best: bool = True,
) -> str:
    """The final returns as a markdown table, ``Task | <label> | ...`` (the paper's Table 6).

    Cells are ``mean ± std``; the best mean of a row is bold; a missing cell is ``-``;
    when cells have different seed counts each cell shows its ``(n=...)``.

    Examples:
        >>> t = {("Pendulum-P", "gruode"): {"mean": -150.0, "std": 5.0, "n": 2},
        ...      ("Pendulum-P", "gru"): {"mean": -300.04, "std": 10.0, "n": 2}}
        >>> print(markdown_table(t, ["Pendulum-P"], ["gruode", "gru", "mlp"]))
        | Task | gruode | gru | mlp |
        |---|---:|---:|---:|
        | Pendulum-P | **-150.0 ± 5.0** | -300.0 ± 10.0 | - |
    """
    counts = {cell["n"] for cell in table.values()}
    lines = ["| Task | " + " | ".join(labels) + " |", "|---|" + "---:|" * len(labels)]
    for task in tasks:
        cells = [table.get((task, label)) for label in labels]
        means = [c["mean"] for c in cells if c is not None]
        best = max(means) if means else None
        row = []
        for cell in cells:
            if cell is None:
                row.append("-")
                continue
            text = f"{cell['mean']:.{precision}f} ± {cell['std']:.{precision}f}"
            if len(counts) > 1:
                text += f" (n={cell['n']})"
            if bold_best and len(means) > 1 and cell["mean"] == best:
                text = f"**{text}**"
            row.append(text)
        lines.append(f"| {task} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def write_table_csv(
    table: dict[tuple[str, str], dict[str, Any]], tasks: Sequence[str], labels: Sequence[str], path
) -> Path:
    """One line per (task, label): ``task,label,mean,std,n,seeds,values,frames``.

    Examples:
        >>> import tempfile
        >>> t = {("T", "gru"): {"mean": 2.0, "std": 1.0, "n": 2, "values": [1.0, 3.0],
        ...                     "seeds": [0, 1], "frames": [10, 10]}}
        >>> path = write_table_csv(t, ["T"], ["gru"], Path(tempfile.mkdtemp()) / "results.csv")
        >>> path.read_text().splitlines()[1]
        'T,gru,2.0,1.0,2,0 1,1.0 3.0,10 10'
    """
    path = Path(path)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["task", "label", "mean", "std", "n", "seeds", "values", "frames"])
        for task in tasks:
            for label in labels:
                cell = table.get((task, label))
                if cell is None:
                    continue
                writer.writerow([
                    task, label, cell["mean"], cell["std"], cell["n"],
                    " ".join(map(str, cell["seeds"])), " ".join(map(str, cell["values"])),
                    " ".join(map(str, cell["frames"])),
                ])  # fmt: skip
    return path


# --------------------------------------------------------------------------- figures
def _colors(labels: Sequence[str]) -> dict[str, Any]:
    cmap = plt.get_cmap("tab10")
    return {label: cmap(i % 10) for i, label in enumerate(labels)}


def _save(fig, out_dir: Path, stem: str) -> list[Path]:
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.pdf"]
    for path in paths:
        fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


def plot_curves(
    runs: Sequence[dict[str, Any]],
    tasks: Sequence[str],
    labels: Sequence[str],
    out_dir,
    stem="curves",
) -> list[Path]:
    """Eval return against frames: a panel per task, a line per label, mean ± std over seeds.

    Returns the PNG and PDF paths.

    Examples:
        >>> import tempfile
        >>> runs = [{"task": "T", "label": "gru", "seed": s, "frames": np.array([0, 10]),
        ...          "returns": np.array([0.0, s + 1.0]), "final_frames": 10} for s in (0, 1)]
        >>> [p.suffix for p in plot_curves(runs, ["T"], ["gru"], tempfile.mkdtemp())]
        ['.png', '.pdf']
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    groups = group_runs(runs)
    colors = _colors(labels)
    ncols = min(len(tasks), 3)
    nrows = -(-len(tasks) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.2 * nrows), squeeze=False)
    for ax, task in zip(axes.flat, tasks):
        for label in labels:
            members = groups.get((task, label))
            if not members:
                continue
            x, mean, std = mean_curve(members)
            ax.plot(x, mean, color=colors[label], label=f"{label} (n={len(members)})")
            ax.fill_between(x, mean - std, mean + std, color=colors[label], alpha=0.2, lw=0)
        ax.set_title(task)
        ax.set_xlabel("frames")
        ax.set_ylabel("eval return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(tasks) :]:
        ax.set_visible(False)
    fig.tight_layout()
    return _save(fig, out_dir, stem)


def plot_bars(
    table: dict[tuple[str, str], dict[str, Any]],
    tasks: Sequence[str],
    labels: Sequence[str],
    out_dir,
    stem: str = "bars",
) -> list[Path]:
    """Final returns per label per task (the paper's Figure 6): bars ± std, seeds as dots.

    Returns the PNG and PDF paths.

    Examples:
        >>> import tempfile
        >>> t = {("T", "gru"): {"mean": 2.0, "std": 1.0, "n": 2, "values": [1.0, 3.0]}}
        >>> [p.suffix for p in plot_bars(t, ["T"], ["gru", "mlp"], tempfile.mkdtemp())]
        ['.png', '.pdf']
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    colors = _colors(labels)
    width = 0.8 / max(len(labels), 1)
    fig, ax = plt.subplots(
        figsize=(max(4.0, 1.0 + 1.6 * len(tasks) * max(len(labels), 1) / 3), 3.4)
    )
    for j, label in enumerate(labels):
        for i, task in enumerate(tasks):
            cell = table.get((task, label))
            if cell is None:
                continue
            x = i - 0.4 + width * (j + 0.5)
            ax.bar(x, cell["mean"], width * 0.9, yerr=cell["std"], capsize=3, color=colors[label],
                   label=label if i == min(k for k, t in enumerate(tasks) if (t, label) in table)
                   else None)  # fmt: skip
            ax.scatter(np.full(len(cell["values"]), x), cell["values"], s=8, color="k", zorder=3)
    ax.set_xticks(range(len(tasks)), tasks)
    ax.set_ylabel("final eval return")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, out_dir, stem)


# --------------------------------------------------------------------------- entry
def make_plots(
    runs,
    out_dir,
    *,
    mode: str = "curves",
    name: str | None = None,
    tasks: Sequence[str] | None = None,
    labels: Sequence[str] | None = None,
    label_keys: Sequence[str] = (),
    precision: int = 1,
    bold_best: bool = True,
) -> dict[str, Any]:
    """Read the runs under ``runs``, draw ``mode`` (``curves`` or ``bars``), write the tables.

    Args:
        runs: a folder or folders holding runs (see :func:`find_runs`).
        out_dir: where the figure and ``results.md`` / ``results.csv`` go.

    Keyword Args:
        mode: ``"curves"`` (learning curves) or ``"bars"`` (final returns).
        name: the figure's file stem (default: the mode's name).
        tasks, labels: the rows / columns to show and their order (default: all;
            tasks sorted, labels by :func:`order_labels`).
        label_keys: dotted config keys added to the variant labels.
        precision, bold_best: table formatting.

    Returns:
        ``{"table": markdown, "final": final_returns(...), "files": [paths], "runs": n}``.

    Examples:
        >>> import tempfile
        >>> make_plots(tempfile.mkdtemp(), tempfile.mkdtemp())
        Traceback (most recent call last):
        ...
        FileNotFoundError: no run with an evaluation under ...
    """
    if mode not in ("curves", "bars"):
        raise ValueError(f"mode must be 'curves' or 'bars', got mode={mode!r}")
    loaded = load_runs(runs, label_keys)
    if not loaded:
        raise FileNotFoundError(f"no run with an evaluation under {runs}")
    if tasks:
        loaded = [r for r in loaded if r["task"] in tasks]
    if labels:
        loaded = [r for r in loaded if r["label"] in labels]
    tasks = (
        [t for t in tasks if any(r["task"] == t for r in loaded)]
        if tasks
        else sorted({r["task"] for r in loaded})
    )
    labels = order_labels((r["label"] for r in loaded), preferred=labels)
    final = final_returns(loaded)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if mode == "curves":
        files = plot_curves(loaded, tasks, labels, out_dir, stem=name or "curves")
    else:
        files = plot_bars(final, tasks, labels, out_dir, stem=name or "bars")
    table = markdown_table(final, tasks, labels, precision=precision, bold_best=bold_best)
    n_seeds = sorted({cell["n"] for cell in final.values()})
    note = (
        f"\nFinal eval return (mean ± std over {'/'.join(map(str, n_seeds))} seeds, "
        "each seed's last evaluation).\n"
    )
    (out_dir / "results.md").write_text(table + "\n" + note)
    files += [
        out_dir / "results.md",
        write_table_csv(final, tasks, labels, out_dir / "results.csv"),
    ]
    return {"table": table, "final": final, "files": files, "runs": len(loaded)}


def _as_list(value) -> list | None:
    if value is None:
        return None
    if isinstance(value, str):
        return [value]
    return list(value)


@hydra.main(version_base="1.3", config_path="../conf", config_name="plot")
def main(cfg: DictConfig) -> None:
    """The command line: ``python recipes/plot.py runs=<folder(s)> [key=value ...]``.

    Examples:
        From a shell (see the module docstring and ``conf/plot.yaml``)::

            python recipes/plot.py runs=multirun/20260101-120000 out_dir=docs/results/classic
    """
    cfg = OmegaConf.to_container(cfg, resolve=True)
    result = make_plots(
        _as_list(cfg["runs"]), cfg["out_dir"], mode=cfg["mode"], name=cfg["name"],
        tasks=_as_list(cfg["tasks"]), labels=_as_list(cfg["labels"]),
        label_keys=_as_list(cfg["label_keys"]) or (), precision=cfg["precision"],
        bold_best=cfg["bold_best"],
    )  # fmt: skip
    print(result["table"])
    print(
        f"{result['runs']} runs; wrote " + ", ".join(str(p) for p in result["files"]),
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
