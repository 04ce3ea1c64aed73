"""Learning curves, bars, statistics and results tables from the logs of training runs.

    python recipes/plot.py runs=docs/results/classic/runs out_dir=docs/results/classic
    python recipes/plot.py runs=docs/results/irregular/runs mode=bars out_dir=docs/results/irregular
    python recipes/plot.py runs=docs/results/peer/runs out_dir=docs/results/peer \
        reference=pomdp-baselines-lstm-td3 at_frames=[2000,9000,12000,15000] at_window=[12000,15000]
    python recipes/plot.py 'runs="multirun/x/encoder=gru,seed=1"'   # a path with = or , is quoted

Composition only: the work is in :mod:`torchrl_gruode.analysis` (runs: discovery and
grouping; statistics: AUC / last-k / final, mean ± std with ddof=1, bootstrap CIs,
Welch's p; curves: the figures; tables: results.md). Writes to ``out_dir``:
``curves.png/.pdf`` (one panel per task; ``formats`` picks the files), with ``mode=bars`` also ``bars.png/.pdf``
(final returns), ``results.md`` (printed too), ``results.csv``, ``comparisons.csv``,
and with ``at_frames`` ``at_frames.md/.csv`` and ``at_frames_comparisons.csv`` (the
compared pairs' differences at those frames and over ``at_window``, also in
``at_frames.md``). Every option: ``conf/plot.yaml``.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from torchrl_gruode import analysis as A
from torchrl_gruode.training.validate import PLOT_RULES, validate_config


def _as_list(value: Any) -> list | None:
    return None if value is None else [value] if isinstance(value, str | int) else list(value)


#: The keys of conf/plot.yaml (a campaign's plot config composes it and sets some of them).
KEYS = tuple(k for k in OmegaConf.load(Path(__file__).parents[1] / "conf" / "plot.yaml") if k not in ("defaults", "hydra"))


def check_options(c: dict[str, Any]) -> None:
    """Raise on an option plot.py does not have or a value out of range, before any run is read.

    Examples:
        >>> check_options({"mode": "curves", "n_boot": 0})
        Traceback (most recent call last):
        ...
        ValueError: n_boot=0 is out of range: expected an integer >= 1
        >>> check_options({"mode": "curves", "compare": ["gruode", "gru"]})  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: compare takes a list of pairs, e.g. compare=[[gruode,gru]]; got the entry 'gruode'...
    """
    unknown = sorted(set(c) - set(KEYS) - {"defaults", "hydra"})  # those two: the yaml loaded raw
    if unknown:
        raise ValueError(f"plot.py takes no option {unknown}; its options are {sorted(KEYS)} (conf/plot.yaml)")
    if c.get("mode") not in ("curves", "bars"):
        raise ValueError(f"mode must be 'curves' or 'bars', got mode={c.get('mode')!r}")
    validate_config(c, PLOT_RULES)
    A.check_label_keys(_as_list(c.get("label_keys")) or ())
    for pair in c.get("compare") or ():
        if isinstance(pair, str):
            raise ValueError(f"compare takes a list of pairs, e.g. compare=[[gruode,gru]]; got the entry "
                             f"{pair!r} in compare={c['compare']!r}")  # fmt: skip
    for task, bounds in (c.get("clip") or {}).items():
        if len(bounds) != 2 or not bounds[0] < bounds[1]:
            raise ValueError(f"clip.{task}={list(bounds)!r}: expected [lo, hi] with lo < hi")


def _warn_unmatched(runs, tasks, variants, pairs) -> None:
    """Warn of each task, variant or compared variant named but in no run (a campaign's plot
    config names all its arms while the campaign is under way: not an error)."""
    have = {"task": sorted({r["task"] for r in runs}), "variant": sorted({r["variant"] for r in runs})}
    named = {"task": tasks or [], "variant": [*(variants or []), *(v for p in pairs or () for v in p)]}
    for field in ("task", "variant"):
        missing = sorted(set(named[field]) - set(have[field]))
        if missing:
            warnings.warn(f"no run has {field} {missing} (left out); the runs have {field}s {have[field]}",
                          stacklevel=3)  # fmt: skip


def report(cfg: DictConfig) -> dict[str, Any]:
    """Everything the command line does; returns the summary, tables and files written.

    Examples:
        >>> import tempfile
        >>> cfg = OmegaConf.load("conf/plot.yaml")
        >>> cfg.runs = tempfile.mkdtemp()
        >>> report(cfg)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        FileNotFoundError: no run with an evaluation under ...
    """
    c = OmegaConf.to_container(cfg, resolve=True)
    check_options(c)
    formats = A.check_formats(_as_list(c["formats"]))
    runs = A.load_runs(_as_list(c["runs"]), _as_list(c["label_keys"]) or ())
    if not runs:
        raise FileNotFoundError(f"no run with an evaluation under {c['runs']}")
    tasks, variants = _as_list(c["tasks"]), _as_list(c["labels"])
    _warn_unmatched(runs, tasks, variants, c["compare"])
    runs = A.select_runs(runs, tasks=tasks, variants=variants)
    refs = []
    for key in _as_list(c["reference"]) or []:
        if key not in c["references"]:
            raise ValueError(f"unknown reference={key!r}; conf/plot.yaml's references: "
                             f"{sorted(c['references'])}")  # fmt: skip
        ref = c["references"][key]
        if not ("level" in ref or ("frames" in ref and "returns" in ref)):
            raise ValueError(f"reference {key!r} needs a level, or frames and returns; got keys {sorted(ref)}")
        refs.append(ref)
    names, out = c["names"] or {}, Path(c["out_dir"])
    summary = A.summarize(runs, k=c["k"])
    stats = {"level": c["level"], "n_boot": c["n_boot"], "seed": c["seed"]}
    rows = A.comparisons(summary, c["compare"], tasks=tasks, **stats)
    fig = A.curves_figure(runs, tasks=tasks, variants=variants, names=names, reference=refs,
                          clip=c["clip"], level=c["level"], seed=c["seed"])  # fmt: skip
    stem = c["name"] or c["mode"]
    files = A.save_figure(fig, out, stem if c["mode"] == "curves" else "curves", formats=formats)
    if c["mode"] == "bars":
        bars = A.bars_figure(summary, metric="final", tasks=tasks, variants=variants, names=names)
        files += A.save_figure(bars, out, stem, formats=formats)
    text = A.results_markdown(summary, rows, tasks=tasks, variants=variants, names=names,
                              precision=c["precision"], bold_best=c["bold_best"],
                              level=c["level"], n_boot=c["n_boot"], seed=c["seed"],
                              reference=refs)  # fmt: skip
    (out / "results.md").write_text(text)
    files += [out / "results.md", A.results_csv(summary, out / "results.csv"),
              A.comparisons_csv(rows, out / "comparisons.csv")]  # fmt: skip
    at = None
    if c["at_frames"]:
        window = tuple(c["at_window"]) if c["at_window"] else None
        at = A.returns_at_frames(runs, c["at_frames"], window=window)
        at_summary = A.at_frames_summary(at)
        at_metrics = list(next(iter(at_summary.values())))
        at_rows = A.comparisons(at_summary, c["compare"], tasks=tasks, metrics=at_metrics,
                                **stats)  # fmt: skip
        at_text = A.at_frames_table(at, names=names, precision=c["precision"])
        if at_rows:  # the same pairs as results.md, at each frame and over the window
            at_text += (f"\n\nDifferences (a - b) at those frames, {c['level']:.0%} bootstrap "
                        "CI, Welch's p:\n\n")
            at_text += A.comparison_table(at_rows, names=names, precision=c["precision"])
        (out / "at_frames.md").write_text(
            at_text + "\n\nEval return at the given frames: mean "
            "± std over seeds (ddof=1), seed values in brackets.\n"
        )
        files += [out / "at_frames.md", A.at_frames_csv(at, out / "at_frames.csv"),
                  A.comparisons_csv(at_rows, out / "at_frames_comparisons.csv")]  # fmt: skip
        text += "\n" + at_text + "\n"
    return {"summary": summary, "comparisons": rows, "at_frames": at, "text": text,
            "files": files, "runs": len(runs)}  # fmt: skip


@hydra.main(version_base="1.3", config_path="../conf", config_name="plot")
def main(cfg: DictConfig) -> None:
    """The command line: ``python recipes/plot.py runs=<folder(s)> [key=value ...]``."""
    result = report(cfg)
    print(result["text"], end="")
    print(f"{result['runs']} runs; wrote " + ", ".join(map(str, result["files"])), file=sys.stderr)


if __name__ == "__main__":
    main()
