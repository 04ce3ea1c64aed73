"""Run discovery: find training runs on disk, read their eval curves and configs, group them.

A *run folder* is any folder holding ``run_info.json`` (written by ``recipes/train.py``).
Nothing but files is read:

* ``logs/scalars/eval/return.csv`` (TorchRL's CSV logger, lines ``frames,return``), or
  ``summary.json``'s eval history when there is no CSV;
* ``run_info.json``: its ``config`` (the resolved Hydra config; ``config.yaml`` beside it
  when ``run_info.json`` has none) and ``git.commit`` (the commit that produced the run;
  ``"unrecorded"`` for runs older than that key).

Grouping (:func:`task_label`, :func:`variant_label`): the task is ``env.name`` (plus
``-irregular`` when the env samples its intervals), the variant the encoder (plus ``+dt``
when it reads the env's interval; for an algorithm other than SAC ``-<algo>``, or the
algorithm alone for one with an encoder of its own: :func:`load_runs`), and the runs
of one ``(task, variant)`` are its seeds.

Examples:
    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> _ = write_fake_run(root / "a", task="Pendulum-V", encoder="gru", seed=0,
    ...                    frames=[1000, 2000], returns=[-1200.0, -900.0])
    >>> [(r["task"], r["variant"], r["seed"], r["final_return"]) for r in load_runs(root)]
    [('Pendulum-V', 'gru', 0, -900.0)]
"""

from __future__ import annotations

import csv
import functools
import json
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "RETURN_CSV",
    "TASK_ORDER",
    "VARIANT_ORDER",
    "check_label_keys",
    "find_runs",
    "group_runs",
    "load_run",
    "load_runs",
    "order_tasks",
    "order_variants",
    "read_scalar_csv",
    "run_commit",
    "select_runs",
    "task_label",
    "variant_label",
    "write_fake_run",
]

#: Where TorchRL's CSV logger writes the eval return of a run.
RETURN_CSV = Path("logs", "scalars", "eval", "return.csv")
#: Task order of figures and tables: the paper's Table 1 (each irregular task after its
#: regular one), then any other task alphabetically.
TASK_ORDER = (
    "Pendulum-P", "Pendulum-V", "CartPole-P", "CartPole-V", "AntBLT-P", "AntBLT-V",
    "WalkerBLT-P", "WalkerBLT-V", "HopperBLT-P", "HopperBLT-V", "HalfCheetahBLT-P",
    "HalfCheetahBLT-V", "HalfCheetahDir", "SemiCircle", "Wind",
)  # fmt: skip
#: Encoder order of tables and legends (then any other variant alphabetically).
VARIANT_ORDER = ("gruode", "gru", "lstm", "mlp", "framestack", "oracle")
UNRECORDED = "unrecorded"
#: The algorithm variants are not suffixed with (see :func:`load_runs`).
DEFAULT_ALGO = "sac"


# --------------------------------------------------------------------------- files
def find_runs(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    """Every run folder (a folder holding ``run_info.json``) at or below ``paths``, sorted.

    Args:
        paths: one folder or several: run folders, Hydra multirun folders, anything above.

    Raises:
        FileNotFoundError: a path does not exist.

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

    A step logged twice (a resumed run logs again what followed its last checkpoint)
    keeps its last value.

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


def _logged_twice(path: Path) -> bool:
    with open(path, newline="") as f:
        steps = [row[0].strip() for row in csv.reader(f) if len(row) >= 2 and row[0].strip()]
    return len(set(steps)) < len(steps)


def _get(config: dict, dotted: str, default: Any = None) -> Any:
    node: Any = config
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return node


def _read_config(run_dir: Path, info: dict) -> dict:
    """The run's config, with keys moved since it was recorded at their new place."""
    from torchrl_gruode.training.schema import upgrade_config

    config = info.get("config")
    if config:
        return upgrade_config(config)
    if (run_dir / "config.yaml").is_file():
        from omegaconf import OmegaConf

        config = OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml"), resolve=False)
        return upgrade_config(config)
    return {}


def run_commit(info: dict) -> str:
    """The commit that produced a run: ``run_info.json``'s ``git.commit``, or ``"unrecorded"``.

    A run made from a checkout with uncommitted changes (``git.dirty`` true) reads
    ``<commit>+dirty``.

    Examples:
        >>> run_commit({"git": {"commit": "0123456789abcdef", "dirty": False}})
        '0123456789abcdef'
        >>> run_commit({"git": {"commit": "0123456789abcdef", "dirty": True}})
        '0123456789abcdef+dirty'
        >>> run_commit({})
        'unrecorded'
    """
    git = info.get("git")
    commit = git.get("commit") if isinstance(git, dict) else None
    if not commit:
        return UNRECORDED
    return f"{commit}+dirty" if git.get("dirty") else str(commit)


# --------------------------------------------------------------------------- labels
def task_label(config: dict) -> str:
    """The task a run belongs to: ``env.name``, plus ``-irregular`` when ``dt_sampling`` is set.

    Examples:
        >>> task_label({"env": {"name": "Pendulum-P", "options": {}}})
        'Pendulum-P'
        >>> task_label({"env": {"name": "Pendulum-P", "options": {"dt_sampling": "uniform"}}})
        'Pendulum-P-irregular'
        >>> task_label({"env": {"name": "Pendulum-P-irregular", "options": {"dt_sampling": "u"}}})
        'Pendulum-P-irregular'
    """
    name = str(_get(config, "env.name"))
    if _get(config, "env.options.dt_sampling") is not None and not name.endswith("-irregular"):
        name += "-irregular"
    return name


def variant_label(config: dict, label_keys: Sequence[str] = ()) -> str:
    """The variant (curve, column, bar) a run belongs to, as a short raw key.

    ``encoder.name``; ``+dt`` when the encoder reads the env's interval
    (``encoder.use_env_dt`` true or ``"d"`` in ``encoder.inputs``); then
    `` key=value`` for each dotted key of ``label_keys`` (a key the run's config
    predates reads as the schema's default, the value the run had). (:func:`load_runs` appends
    ``-<algo.name>`` when a run it loads uses another algorithm than SAC.)

    Examples:
        >>> cfg = {"encoder": {"name": "gru", "inputs": "oard", "use_env_dt": False},
        ...        "algo": {"name": "td3"}}
        >>> variant_label(cfg)
        'gru+dt'
        >>> variant_label(cfg, ["algo.name"])
        'gru+dt algo.name=td3'
        >>> variant_label({"encoder": {"name": "gruode", "inputs": "oar", "use_env_dt": False}})
        'gruode'
        >>> variant_label({"encoder": {"name": "lstm"}}, ["init"])  # recorded before `init` existed
        'lstm init=torch'
    """
    enc = _get(config, "encoder", {}) or {}
    label = str(enc.get("name"))
    if enc.get("use_env_dt") or "d" in str(enc.get("inputs", "")):
        label += "+dt"
    for key in label_keys:
        value = _get(config, key, _MISSING)
        label += f" {key}={_schema_default(key) if value is _MISSING else value}"
    return label


_MISSING = object()


def check_label_keys(label_keys: Sequence[str]) -> None:
    """Raise on a ``label_keys`` entry that is no key of the training config.

    A key is known when the training schema has it (``algo.*`` in any registered algorithm's
    schema, ``logger.*`` in any logger's), or when it lies under a free-form node of the schema
    (``env.options.*``), whose keys only the runs' configs know.

    Examples:
        >>> check_label_keys(["loss.target_encoders", "env.options.dynamics", "algo.name", "algo.decode_state"])
        >>> check_label_keys(["loss.target_encoder"])
        Traceback (most recent call last):
        ...
        ValueError: label_keys entry 'loss.target_encoder' is no key of the training config (conf/train.yaml); did you mean one of ['loss.target_encoders']?
    """
    import difflib

    schemas = _label_schemas()
    for key in label_keys:
        if not isinstance(key, str) or not key:
            raise ValueError(f"label_keys entries are dotted config keys, got {key!r}")
        if any(_schema_has(schema, key.split(".")) for schema in schemas):
            continue
        known = sorted({k for schema in schemas for k in _dotted_keys(schema)})
        close = difflib.get_close_matches(key, known, n=3)
        hint = f"; did you mean one of {close}?" if close else ""
        raise ValueError(f"label_keys entry {key!r} is no key of the training config (conf/train.yaml){hint}")


@functools.cache
def _label_schemas() -> tuple:
    """The training schema once per algorithm and logger schema (their keys differ)."""
    from omegaconf import OmegaConf

    from torchrl_gruode.training.schema import ALGO_CONFIGS, LOGGER_CONFIGS, TrainConfig

    out = []
    for algo in ALGO_CONFIGS.values():
        for logger in LOGGER_CONFIGS.values():
            schema = OmegaConf.structured(TrainConfig)
            schema.algo, schema.logger = OmegaConf.structured(algo), OmegaConf.structured(logger)
            out.append(schema)
    return tuple(out)


def _schema_has(node, parts: list[str]) -> bool:
    """Whether the dotted key ``parts`` exists in ``node`` (a MISSING value counts), or lies under
    a free-form node (a plain dict field of the schema: any key below it)."""
    from omegaconf import DictConfig, OmegaConf

    for part in parts:
        if not isinstance(node, DictConfig):
            return False  # a value reached before the key ends
        if OmegaConf.get_type(node) is dict:
            return True  # free-form (env.options): the runs' configs know its keys
        if part not in list(node.keys()):
            return False
        node = node._get_node(part)
    return True


def _dotted_keys(node, prefix: str = "") -> list[str]:
    from omegaconf import DictConfig

    keys = []
    for k, v in node.items_ex(resolve=False) if isinstance(node, DictConfig) else ():
        keys += [f"{prefix}{k}", *_dotted_keys(v, f"{prefix}{k}.")]
    return keys


def _schema_default(dotted: str) -> Any:
    """The training schema's default of a dotted key (None where the schema has none)."""
    from omegaconf import OmegaConf

    return OmegaConf.select(_schema_defaults(), dotted, default=None)


@functools.cache
def _schema_defaults():
    """The training schema with its defaults, built once (not once per run and key)."""
    from omegaconf import OmegaConf

    from torchrl_gruode.training.schema import TrainConfig

    return OmegaConf.structured(TrainConfig)


def _rank(order: Sequence[str], name: str, base: str) -> tuple[int, str]:
    return (order.index(base) if base in order else len(order)), name


def order_tasks(tasks: Iterable[str], preferred: Sequence[str] | None = None) -> list[str]:
    """Distinct tasks: ``preferred`` first in its order, then :data:`TASK_ORDER`, then by name.

    An irregular task comes right after its regular one.

    Examples:
        >>> order_tasks(["CartPole-V", "Pendulum-V-irregular", "Pendulum-V", "Zeta", "Pendulum-P"])
        ['Pendulum-P', 'Pendulum-V', 'Pendulum-V-irregular', 'CartPole-V', 'Zeta']
    """
    tasks = set(tasks)
    head = [t for t in (preferred or []) if t in tasks]

    def rank(task: str):
        base = task.removesuffix("-irregular")
        return (*_rank(TASK_ORDER, base, base), task.endswith("-irregular"))

    return head + sorted(tasks - set(head), key=rank)


def order_variants(labels: Iterable[str], preferred: Sequence[str] | None = None) -> list[str]:
    """Distinct variants: ``preferred`` first in its order, then by :data:`VARIANT_ORDER`.

    Variants rank by their encoder (the part before ``+``, ``-`` or a space), then by name.

    Examples:
        >>> order_variants(["mlp", "gru+dt", "gru", "gruode+dt", "sth", "lstm-td3"])
        ['gruode+dt', 'gru', 'gru+dt', 'lstm-td3', 'mlp', 'sth']
        >>> order_variants(["mlp", "gru"], preferred=["mlp"])
        ['mlp', 'gru']
    """
    labels = set(labels)
    head = [lab for lab in (preferred or []) if lab in labels]

    def rank(label: str) -> tuple[int, str]:
        base = label.split("+")[0].split(" ")[0].split("-")[0]
        return _rank(VARIANT_ORDER, label, base)

    return head + sorted(labels - set(head), key=rank)


# --------------------------------------------------------------------------- runs
def load_run(run_dir: str | Path, label_keys: Sequence[str] = ()) -> dict[str, Any] | None:
    """One run's eval curve, labels and provenance, or None (with a warning) without an eval.

    Returns a dict with ``path``, ``task``, ``variant``, ``seed``, ``algo``, ``config``,
    ``commit`` (:func:`run_commit`), ``resumed`` (the run was resumed from a checkpoint:
    ``run_info.json`` records earlier starts, or, for runs older than that record, the
    CSV logs a step twice), ``frames`` and ``returns`` (the eval curve, arrays),
    ``final_frames`` and ``final_return`` (its last evaluation).

    Examples:
        >>> import tempfile
        >>> run = write_fake_run(Path(tempfile.mkdtemp()), task="Pendulum-V", encoder="gruode",
        ...                      seed=3, frames=[200, 400], returns=[-1200.5, -900.25])
        >>> r = load_run(run)
        >>> r["task"], r["variant"], r["seed"], r["final_frames"], r["final_return"], r["commit"]
        ('Pendulum-V', 'gruode', 3, 400, -900.25, 'unrecorded')
    """
    run_dir = Path(run_dir)
    info = json.loads((run_dir / "run_info.json").read_text() or "{}")
    config = _read_config(run_dir, info)
    csv_path = run_dir / RETURN_CSV
    resumed = False
    if csv_path.is_file():
        frames, returns = read_scalar_csv(csv_path)
        resumed = _logged_twice(csv_path)
    elif (run_dir / "summary.json").is_file():
        history = json.loads((run_dir / "summary.json").read_text())["history"]["eval"]
        frames = np.array([h["frames"] for h in history], dtype=np.int64)
        returns = np.array([h["mean"] for h in history], dtype=np.float64)
    else:
        frames = returns = np.array([])
    if len(frames) == 0:
        warnings.warn(f"{run_dir}: no evaluation logged yet, skipped", stacklevel=2)
        return None
    resumed = resumed or bool(info.get("earlier_starts"))
    return {
        "path": run_dir,
        "task": task_label(config),
        "variant": variant_label(config, label_keys),
        "seed": config.get("seed"),
        "algo": _get(config, "algo.name"),
        "config": config,
        "commit": run_commit(info),
        "resumed": resumed,
        "frames": frames,
        "returns": returns,
        "final_frames": int(frames[-1]),
        "final_return": float(returns[-1]),
    }


def load_runs(
    paths: str | Path | Iterable[str | Path], label_keys: Sequence[str] = ()
) -> list[dict[str, Any]]:
    """:func:`load_run` of every run :func:`find_runs` finds (runs without eval left out).

    A run of an algorithm (``algo.name``) other than the default SAC gets ``-<algo>``
    appended to its variant (``gruode-td3``; SAC's stays ``gruode``), so that algorithms
    are never pooled, a TD3 run is named as such, and a SAC variant has the same name (and
    colour) in every figure. An algorithm with an encoder of its own (one that builds it by
    ``make_encoder``: PEARL's context encoder, VRM's models) has no use for
    ``encoder.name``, so its variant is the algorithm's name in its place (``pearl``,
    ``vrm+dt``).

    Examples:
        >>> import tempfile
        >>> root = Path(tempfile.mkdtemp())
        >>> for algo in ("td3", "sac"):
        ...     _ = write_fake_run(root / algo, task="Pendulum-V", encoder="gruode", algo=algo,
        ...                        seed=0, frames=[1000], returns=[-500.0])
        >>> sorted(r["variant"] for r in load_runs(root))
        ['gruode', 'gruode-td3']
        >>> [r["variant"] for r in load_runs(root / "sac")]
        ['gruode']
        >>> _ = write_fake_run(root / "pearl", task="Pendulum-V", encoder="gruode", algo="pearl",
        ...                    seed=0, frames=[1000], returns=[-500.0])
        >>> sorted(r["variant"] for r in load_runs(root))
        ['gruode', 'gruode-td3', 'pearl']
        >>> load_runs(tempfile.mkdtemp())
        []
    """
    runs = [load_run(p, label_keys) for p in find_runs(paths)]
    runs = [r for r in runs if r is not None]
    for r in runs:
        if r["algo"] in (DEFAULT_ALGO, None):
            continue
        if _has_own_encoder(r["algo"]):
            encoder = str(_get(r["config"], "encoder.name"))
            r["variant"] = r["algo"] + r["variant"].removeprefix(encoder)
        else:
            r["variant"] = f"{r['variant']}-{r['algo']}"
    return runs


@functools.cache
def _has_own_encoder(algo: str | None) -> bool:
    """Whether the registered algorithm ``algo`` builds an encoder of its own (False if unknown)."""
    from torchrl_gruode.algorithms import get_algorithm  # torch: only when a run needs it

    try:
        return hasattr(get_algorithm(str(algo)), "make_encoder")
    except ValueError:  # not registered here (another library's algorithm)
        return False


def _seed_key(run: dict[str, Any]) -> tuple:
    seed = run["seed"]
    return (0, seed, "") if isinstance(seed, int) else (1, 0, str(seed))


def select_runs(
    runs: Sequence[dict[str, Any]],
    *,
    tasks: Sequence[str] | None = None,
    variants: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """The runs of the given tasks and variants (None: all); an unknown name is an error.

    Examples:
        >>> runs = [{"task": "T", "variant": v} for v in ("gru", "mlp")]
        >>> [r["variant"] for r in select_runs(runs, variants=["mlp"])]
        ['mlp']
        >>> select_runs(runs, tasks=["U"])
        Traceback (most recent call last):
        ...
        ValueError: no runs of tasks=['U']; the runs have tasks ['T']
    """
    for field, wanted in (("task", tasks), ("variant", variants)):
        if wanted:
            have = sorted({r[field] for r in runs})
            if not set(wanted) & set(have):
                raise ValueError(
                    f"no runs of {field}s={list(wanted)}; the runs have {field}s {have}"
                )
            runs = [r for r in runs if r[field] in wanted]
    return list(runs)


def group_runs(runs: Iterable[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """Runs by ``(task, variant)``, each group sorted by seed.

    Warns when a group holds one seed twice (the runs differ in something the variant
    does not show, or a run is duplicated) or runs that end at different frames.

    Examples:
        >>> runs = [{"task": "T", "variant": "gru", "seed": s, "final_frames": 10} for s in (1, 0)]
        >>> groups = group_runs(runs)
        >>> list(groups), [r["seed"] for r in groups["T", "gru"]]
        ([('T', 'gru')], [0, 1])
    """
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for run in runs:
        groups.setdefault((run["task"], run["variant"]), []).append(run)
    for (task, variant), members in groups.items():
        members.sort(key=_seed_key)
        seeds = [r["seed"] for r in members]
        if len(set(seeds)) < len(seeds):
            warnings.warn(
                f"{task} / {variant}: seeds {seeds} repeat; the runs differ in something the "
                "variant does not show (add it with label_keys=[...]) or a run is duplicated",
                stacklevel=2,
            )
        budgets = sorted({r["final_frames"] for r in members})
        if len(budgets) > 1:
            warnings.warn(
                f"{task} / {variant}: runs end at different frames {budgets}; "
                "the final returns mix budgets (a run still going?)",
                stacklevel=2,
            )
    return groups


# --------------------------------------------------------------------------- test data
def write_fake_run(
    run_dir: str | Path,
    *,
    task: str,
    encoder: str,
    seed: int,
    frames: Sequence[int],
    returns: Sequence[float],
    algo: str = "sac",
    use_env_dt: bool = False,
    commit: str | None = None,
    irregular: bool = False,
    config: Mapping[str, Any] | None = None,
) -> Path:
    """Write a minimal run folder (``run_info.json`` + eval CSV), for examples and tests.

    ``config``: more keys of the recorded config, dotted (``{"precision": "bf16"}``,
    ``{"loss.target_encoders": False}``).

    Examples:
        >>> import tempfile
        >>> run = write_fake_run(Path(tempfile.mkdtemp()) / "r", task="CartPole-V",
        ...                      encoder="mlp", seed=1, frames=[1000], returns=[50.0],
        ...                      config={"loss.kl_weight": 0.0})
        >>> (run / RETURN_CSV).read_text()
        '1000,50.0\\n'
        >>> json.loads((run / "run_info.json").read_text())["config"]["loss"]
        {'kl_weight': 0.0}
    """
    if len(frames) != len(returns):
        raise ValueError(
            f"frames and returns must have the same length, got {len(frames)} and {len(returns)}"
        )
    run_dir = Path(run_dir)
    (run_dir / RETURN_CSV).parent.mkdir(parents=True, exist_ok=True)
    options = {"dt_sampling": "uniform", "delta": 0.05} if irregular else {}
    recorded: dict[str, Any] = {
        "seed": seed,
        "env": {"name": task, "options": options},
        "algo": {"name": algo},
        "encoder": {"name": encoder, "inputs": "oar", "use_env_dt": use_env_dt},
    }
    for dotted, value in (config or {}).items():
        *parents, leaf = dotted.split(".")
        node = recorded
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    info: dict[str, Any] = {"config": recorded}
    if commit is not None:
        info["git"] = {"commit": commit, "dirty": False}
    (run_dir / "run_info.json").write_text(json.dumps(info))
    (run_dir / RETURN_CSV).write_text("".join(f"{f},{r}\n" for f, r in zip(frames, returns)))
    return run_dir
