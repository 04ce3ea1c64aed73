"""What the context knows: a UMAP of z_t coloured by the hidden state, and a linear probe's R^2.

    python recipes/latent.py ckpt_path=outputs/Pendulum-P/gruode-sac/seed0_20260101-120000
    python recipes/latent.py ckpt_path=<run>/checkpoints/step_0000050000 hidden=[theta_dot,theta]
    python recipes/latent.py 'ckpt_path="multirun/x/encoder=gru,seed=1"'  # quote = and , in paths

Rebuilds the agent of a checkpoint (``ckpt_path``: a run folder, whose
``checkpoints/latest`` is used, a ``checkpoints`` folder, a checkpoint folder or its
``state.pt``), plays ``episodes`` episodes of the evaluation env with the
deterministic policy and records, at every step t, the actor's context mean
``z_t`` (``actor_context_loc``) and the full observation of the env (``"state"``).
From them:

* a ridge-regression probe ``z_t -> hidden quantity``, fit on a random 70% of the
  *episodes* and scored (R^2) on the other episodes, so the probe is tested on
  trajectories it has not seen (:func:`probe`);
* a 2-D UMAP projection of ``z_t`` coloured by each hidden quantity (the paper's
  Figure 3), with the probe's predictions on the held-out episodes beside it.

The hidden quantities (``hidden``; :func:`hidden_names`) are entries of the full
observation of the task (``config.env.name``), named for the classic systems
(Pendulum: ``cos_theta, sin_theta, theta_dot`` and the derived angle ``theta`` =
atan2(sin, cos); CartPole: ``x, x_dot, theta, theta_dot``) and ``s<i>`` (entry i)
everywhere, or given as integers. The default is the task's first unobserved
entry (Pendulum-P: ``theta_dot``, CartPole-P: ``x_dot``, CartPole-V: ``x``), except
on Pendulum-V, where it is the angle ``theta`` (the first unobserved entry there is
``cos_theta``). ``theta`` wraps at ±pi, which a linear probe cannot follow; probe
``[cos_theta,sin_theta]`` for a wrap-free view.

Writes ``<name>.png``, ``<name>.pdf``, ``<name>.json`` (R^2 per quantity, split,
settings) and ``<name>.npz`` (z, the states, the episode of each step) to
``out_dir`` (default: ``<run folder>/latent/<checkpoint name>``), and prints
``probe_r2=<value>`` (the mean over the hidden quantities; one
``probe_r2[<name>]=<value>`` line each as well when there are several). Everything
is seeded by ``seed``.
"""

from __future__ import annotations

import inspect
import json
import math
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import hydra
import matplotlib
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from torchrl.envs import ExplorationType, set_exploration_type  # noqa: E402

from torchrl_gruode.envs import env_info  # noqa: E402
from torchrl_gruode.training.config import env_spec  # noqa: E402
from torchrl_gruode.training.restore import find_checkpoint, load_agent  # noqa: E402

#: Names of the full-observation entries of the classic systems.
STATE_NAMES: dict[str, tuple[str, ...]] = {
    "Pendulum": ("cos_theta", "sin_theta", "theta_dot"),
    "CartPole": ("x", "x_dot", "theta", "theta_dot"),
}


# --------------------------------------------------------------------------- hidden state
def _system(task: str) -> str:
    return env_info(task)["system"]


def state_names(task: str) -> list[str]:
    """Names of the full observation's entries of ``task`` (``s<i>`` where unnamed).

    Examples:
        >>> state_names("Pendulum-P")
        ['cos_theta', 'sin_theta', 'theta_dot']
        >>> state_names("SemiCircle")
        ['s0', 's1', 's2', 's3']
    """
    info = env_info(task)
    return list(STATE_NAMES.get(info["system"], [f"s{i}" for i in range(info["state_dim"])]))


def hidden_names(task: str, hidden: str | int | Sequence[str | int] | None = None) -> list[str]:
    """The hidden quantities to probe, as names (see the module docstring for the rule).

    Examples:
        >>> hidden_names("Pendulum-P"), hidden_names("Pendulum-V"), hidden_names("CartPole-V")
        (['theta_dot'], ['theta'], ['x'])
        >>> hidden_names("CartPole-P", [1, "theta_dot"])
        ['x_dot', 'theta_dot']
        >>> hidden_names("Pendulum-F")
        Traceback (most recent call last):
        ...
        ValueError: Pendulum-F observes its whole state; name the quantities with hidden=[...]
    """
    names = state_names(task)
    if hidden is None:
        info = env_info(task)
        if info["system"] == "Pendulum" and info["observed_indices"] == (2,):
            return ["theta"]
        missing = [i for i in range(info["state_dim"]) if i not in info["observed_indices"]]
        if not missing:
            raise ValueError(
                f"{task} observes its whole state; name the quantities with hidden=[...]"
            )
        return [names[missing[0]]]
    if isinstance(hidden, str | int):
        hidden = [hidden]
    out = []
    for h in hidden:
        if isinstance(h, int) or (isinstance(h, str) and h.isdigit()):
            out.append(names[int(h)])
        elif h in names or (h == "theta" and _system(task) == "Pendulum"):
            out.append(h)
        else:
            raise ValueError(
                f"unknown hidden quantity {h!r} for {task}; choose from {names} or an index"
            )
    return out


def hidden_values(states: np.ndarray, task: str, names: Sequence[str]) -> np.ndarray:
    """The quantities ``names`` of full observations ``states [N, state_dim]``: ``[N, len(names)]``.

    Examples:
        >>> s = np.array([[0.0, 1.0, 2.5]])  # cos, sin, theta_dot
        >>> hidden_values(s, "Pendulum-V", ["theta", "theta_dot"]).round(4).tolist()
        [[1.5708, 2.5]]
    """
    all_names = state_names(task)
    cols = []
    for name in names:
        if name == "theta" and _system(task) == "Pendulum":
            cols.append(np.arctan2(states[:, 1], states[:, 0]))
        else:
            cols.append(states[:, all_names.index(name)])
    return np.stack(cols, axis=-1).astype(np.float64)


# --------------------------------------------------------------------------- probe
def ridge_fit(x: np.ndarray, y: np.ndarray, alpha: float = 1.0) -> dict[str, np.ndarray]:
    """Closed-form ridge regression ``y ~ x`` on standardised features, intercept unpenalised.

    Args:
        x: ``[N, D]`` features.
        y: ``[N]`` or ``[N, K]`` targets.
        alpha: the L2 penalty on the weights of the standardised features.

    Returns:
        The fitted parameters, for :func:`ridge_predict`.

    Examples:
        >>> x = np.arange(10.0)[:, None]
        >>> model = ridge_fit(x, 2 * x[:, 0] + 1, alpha=0.0)
        >>> ridge_predict(model, np.array([[20.0]])).round(6).tolist()
        [41.0]
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    mean, std = x.mean(0), x.std(0)
    std = np.where(std > 1e-12, std, 1.0)
    xs = (x - mean) / std
    y_mean = y.mean(0)
    gram = xs.T @ xs + alpha * np.eye(x.shape[1])
    weight = np.linalg.lstsq(gram, xs.T @ (y - y_mean), rcond=None)[0]
    return {"mean": mean, "std": std, "weight": weight, "bias": y_mean}


def ridge_predict(model: dict[str, np.ndarray], x: np.ndarray) -> np.ndarray:
    """Predictions of a :func:`ridge_fit` model.

    Examples:
        >>> model = ridge_fit(np.eye(3), np.array([1.0, 2.0, 3.0]), alpha=1e-9)
        >>> ridge_predict(model, np.eye(3)).round(4).tolist()
        [1.0, 2.0, 3.0]
    """
    xs = (np.asarray(x, dtype=np.float64) - model["mean"]) / model["std"]
    return xs @ model["weight"] + model["bias"]


def r2_score(y: np.ndarray, pred: np.ndarray) -> np.ndarray | float:
    """Coefficient of determination ``1 - SSE / SST`` per column (NaN for a constant target).

    Examples:
        >>> float(r2_score(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 3.0])))
        1.0
        >>> float(r2_score(np.array([1.0, 2.0, 3.0]), np.array([2.0, 2.0, 2.0])))
        0.0
    """
    y, pred = np.asarray(y, dtype=np.float64), np.asarray(pred, dtype=np.float64)
    sse = ((y - pred) ** 2).sum(0)
    sst = ((y - y.mean(0)) ** 2).sum(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r2 = np.where(sst > 0, 1.0 - sse / np.where(sst > 0, sst, 1.0), np.nan)
    return float(r2) if r2.ndim == 0 else r2


def split_episodes(
    n_episodes: int, train_fraction: float = 0.7, seed: int = 0
) -> tuple[list, list]:
    """A seeded split of episode indices into train and held-out (each at least one).

    Examples:
        >>> train, test = split_episodes(10, 0.7, seed=0)
        >>> len(train), len(test), sorted(train + test) == list(range(10))
        (7, 3, True)
    """
    if n_episodes < 2:
        raise ValueError(f"the probe needs at least 2 episodes (one held out), got {n_episodes}")
    order = np.random.default_rng(seed).permutation(n_episodes)
    n_train = min(max(int(round(train_fraction * n_episodes)), 1), n_episodes - 1)
    return sorted(order[:n_train].tolist()), sorted(order[n_train:].tolist())


def probe(
    z: np.ndarray,
    y: np.ndarray,
    episode: np.ndarray,
    *,
    train_fraction: float = 0.7,
    alpha: float = 1.0,
    seed: int = 0,
) -> dict[str, Any]:
    """Ridge probe ``z -> y`` fit on a share of the episodes, scored on the others.

    Args:
        z: ``[N, C]`` contexts.
        y: ``[N, K]`` hidden quantities.
        episode: ``[N]`` the episode index of each row.

    Keyword Args:
        train_fraction: the share of episodes the probe is fit on.
        alpha: the ridge penalty (:func:`ridge_fit`).
        seed: the split's seed.

    Returns:
        ``r2`` and ``r2_train`` (one per column of ``y``), the ``train_episodes`` and
        ``test_episodes``, ``test_mask`` (rows held out) and ``prediction`` (all rows).

    Examples:
        >>> rng = np.random.default_rng(0)
        >>> z = rng.normal(size=(400, 5)); y = z @ np.array([[1.0], [-2.0], [0.5], [0], [0]]) + 3
        >>> out = probe(z, y, np.repeat(np.arange(8), 50), alpha=1e-6)
        >>> bool(out["r2"][0] > 0.999999), out["test_episodes"]
        (True, [1, 7])
    """
    y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
    episodes = np.unique(episode)
    train_idx, test_idx = split_episodes(len(episodes), train_fraction, seed)
    train_ep, test_ep = episodes[train_idx], episodes[test_idx]
    train = np.isin(episode, train_ep)
    model = ridge_fit(z[train], y[train], alpha)
    pred = ridge_predict(model, z)
    return {
        "r2": np.atleast_1d(r2_score(y[~train], pred[~train])).tolist(),
        "r2_train": np.atleast_1d(r2_score(y[train], pred[train])).tolist(),
        "train_episodes": train_ep.tolist(),
        "test_episodes": test_ep.tolist(),
        "test_mask": ~train,
        "prediction": pred,
    }


# --------------------------------------------------------------------------- agent and rollouts
@torch.no_grad()
def collect(policy, env, *, episodes: int, max_steps: int, context_key: str = "actor_context_loc"):
    """Play ``episodes`` deterministic episodes; returns ``z``, ``state``, ``episode``, ``returns``.

    ``z[t]`` is the context the policy computed at step t (from the history up to
    ``o_t``) and ``state[t]`` the env's full observation at the same step.

    Examples:
        >>> from torchrl_gruode.agents import make_agent
        >>> from torchrl_gruode.training import make_task_env
        >>> env = make_task_env("Pendulum-P", seed=0, expose_state=True)
        >>> agent = make_agent(2, 1, hidden_size=8, context_size=3, action_spec=env.action_spec)
        >>> for p in agent.primers:
        ...     env = env.append_transform(p.clone())
        >>> out = collect(agent.policy, env, episodes=2, max_steps=5)
        >>> out["z"].shape, out["state"].shape, out["episode"].tolist()
        ((10, 3), (10, 3), [0, 0, 0, 0, 0, 1, 1, 1, 1, 1])
    """
    zs, states, eps, returns = [], [], [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for i in range(episodes):
            traj = env.rollout(max_steps, policy, auto_reset=True, break_when_any_done=True)
            z = traj.get(context_key).reshape(len(traj), -1)
            zs.append(z.numpy())
            states.append(traj.get("state").reshape(len(traj), -1).numpy())
            eps.append(np.full(len(traj), i))
            returns.append(float(traj.get(("next", "reward")).sum()))
    return {
        "z": np.concatenate(zs).astype(np.float64),
        "state": np.concatenate(states).astype(np.float64),
        "episode": np.concatenate(eps),
        "returns": returns,
    }


# --------------------------------------------------------------------------- projection and figure
def project(z: np.ndarray, *, method: str = "umap", seed: int = 0, **umap_kwargs) -> np.ndarray:
    """A 2-D projection of ``z``: UMAP (``umap-learn``, seeded) or ``pca``.

    ``umap_kwargs`` go to ``umap.UMAP`` (``n_neighbors`` is capped at ``len(z) - 1``;
    keys the installed version does not know are dropped with a warning).

    Examples:
        >>> z = np.random.default_rng(0).normal(size=(50, 4))
        >>> project(z, method="pca").shape
        (50, 2)
    """
    z = np.asarray(z, dtype=np.float64)
    if method == "pca":
        centred = z - z.mean(0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        out = centred @ vt[:2].T
        return np.pad(out, ((0, 0), (0, 2 - out.shape[1])))
    if method != "umap":
        raise ValueError(f"projection must be 'umap' or 'pca', got {method!r}")
    try:
        import umap
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("projection=umap needs umap-learn: pip install -e '.[plot]'") from err
    known = inspect.signature(umap.UMAP).parameters
    kwargs = {k: v for k, v in umap_kwargs.items() if v is not None}
    for key in [k for k in kwargs if k not in known]:
        warnings.warn(f"umap.UMAP has no option {key!r} in this version; ignored", stacklevel=2)
        kwargs.pop(key)
    kwargs["n_neighbors"] = int(min(kwargs.get("n_neighbors", 15), len(z) - 1))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*n_jobs value.*")
        return umap.UMAP(n_components=2, random_state=seed, **kwargs).fit_transform(z)


def plot_latent(
    embedding: np.ndarray,
    hidden: np.ndarray,
    names: Sequence[str],
    result: dict[str, Any],
    y_all: np.ndarray,
    out_dir,
    *,
    stem: str = "latent",
    title: str = "",
    projection: str = "umap",
) -> list[Path]:
    """Per hidden quantity: the projection coloured by it (top) and the probe on held-out steps.

    Args:
        embedding: ``[M, 2]`` projected contexts; ``hidden``: ``[M, K]`` their quantities.
        names: the K quantity names.
        result: :func:`probe`'s output on all N rows; ``y_all``: ``[N, K]`` the targets.
        out_dir: where ``<stem>.png`` and ``<stem>.pdf`` go.

    Examples:
        >>> import tempfile
        >>> rng = np.random.default_rng(0)
        >>> z = rng.normal(size=(60, 3)); y = z[:, :1]; ep = np.repeat(np.arange(3), 20)
        >>> res = probe(z, y, ep)
        >>> paths = plot_latent(z[:, :2], y, ["q"], res, y, tempfile.mkdtemp())
        >>> [p.suffix for p in paths]
        ['.png', '.pdf']
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    k = len(names)
    fig, axes = plt.subplots(2, k, figsize=(4.2 * k, 7.2), squeeze=False)
    test = result["test_mask"]
    for j, name in enumerate(names):
        ax = axes[0, j]
        sc = ax.scatter(embedding[:, 0], embedding[:, 1], c=hidden[:, j], s=4, cmap="viridis")
        fig.colorbar(sc, ax=ax, label=name)
        ax.set_title(f"{projection.upper()} of z_t, coloured by {name}")
        ax.set_xticks([])
        ax.set_yticks([])
        ax = axes[1, j]
        truth, pred = y_all[test, j], result["prediction"][test, j]
        ax.scatter(truth, pred, s=3, alpha=0.5)
        lims = [float(min(truth.min(), pred.min())), float(max(truth.max(), pred.max()))]
        ax.plot(lims, lims, color="k", lw=0.8)
        ax.set_xlabel(f"true {name}")
        ax.set_ylabel("probe prediction (held-out episodes)")
        ax.set_title(f"ridge probe R^2 = {result['r2'][j]:.3f}")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.pdf"]
    for path in paths:
        fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


# --------------------------------------------------------------------------- entry
def analyse(
    ckpt_path: str | Path,
    *,
    episodes: int = 10,
    max_steps: int | None = None,
    hidden: str | int | Sequence[str | int] | None = None,
    context_key: str = "actor_context_loc",
    train_fraction: float = 0.7,
    ridge_alpha: float = 1.0,
    projection: str = "umap",
    umap: dict[str, Any] | None = None,
    max_points: int = 4000,
    seed: int = 0,
    out_dir: str | Path | None = None,
    name: str = "latent",
) -> dict[str, Any]:
    """Everything ``recipes/latent.py`` does; returns what it writes to ``<name>.json``.

    Args:
        ckpt_path: see :func:`~torchrl_gruode.training.restore.find_checkpoint`.

    Keyword Args:
        episodes: episodes to play (at least 2: the probe holds some out).
        max_steps: steps per episode at most (default: the task's episode length).
        hidden: the quantities (:func:`hidden_names`); context_key: which key is z_t.
        train_fraction, ridge_alpha: the probe (:func:`probe`).
        projection: ``"umap"`` or ``"pca"``; umap: ``umap.UMAP`` options;
            max_points: projected points at most (a seeded subsample).
        seed: seeds torch, the env, the split, the subsample and UMAP.
        out_dir: default ``<run folder>/latent/<checkpoint name>``.
        name: the output files' stem.

    Examples:
        >>> analyse("no/such/run")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        FileNotFoundError: no checkpoint at ckpt_path='no/such/run'...
    """
    state_path = find_checkpoint(ckpt_path)
    ckpt_dir = state_path.parent
    run_dir = ckpt_dir.parent.parent if ckpt_dir.parent.name == "checkpoints" else None
    torch.manual_seed(seed)
    agent, env, cfg, state = load_agent(state_path, seed=seed, expose_state=True)
    task = str(cfg.env.name)
    names = hidden_names(task, hidden)
    eval_name = env_spec(cfg, evaluation=True)[0]
    max_steps = int(max_steps or env_info(eval_name)["max_steps"])
    data = collect(
        agent.policy, env, episodes=episodes, max_steps=max_steps, context_key=context_key
    )
    y = hidden_values(data["state"], task, names)
    result = probe(
        data["z"], y, data["episode"], train_fraction=train_fraction, alpha=ridge_alpha, seed=seed
    )

    rng = np.random.default_rng(seed)
    n = len(data["z"])
    keep = (
        np.sort(rng.choice(n, size=max_points, replace=False)) if n > max_points else np.arange(n)
    )
    embedding = project(data["z"][keep], method=projection, seed=seed, **(umap or {}))

    if out_dir is None:
        out_dir = (
            (run_dir / "latent" / ckpt_dir.name) if run_dir is not None else ckpt_dir / "latent"
        )
    out_dir = Path(out_dir)
    encoder = str(cfg.encoder.name)
    title = f"{task} / {encoder} / seed {cfg.seed} / {state.get('frames', '?')} frames"
    files = plot_latent(
        embedding, y[keep], names, result, y, out_dir, stem=name, title=title, projection=projection
    )
    r2 = {n_: float(v) for n_, v in zip(names, result["r2"])}
    finite = [v for v in r2.values() if math.isfinite(v)]
    summary = {
        "ckpt": str(state_path),
        "run_dir": str(run_dir) if run_dir is not None else None,
        "frames": state.get("frames"),
        "task": task,
        "env": eval_name,
        "encoder": encoder,
        "seed": cfg.seed,
        "context_key": context_key,
        "hidden": names,
        "probe_r2": float(np.mean(finite)) if finite else float("nan"),
        "r2": r2,
        "r2_train": {n_: float(v) for n_, v in zip(names, result["r2_train"])},
        "train_episodes": result["train_episodes"],
        "test_episodes": result["test_episodes"],
        "episodes": episodes,
        "steps": n,
        "episode_returns": data["returns"],
        "settings": {
            "train_fraction": train_fraction, "ridge_alpha": ridge_alpha, "projection": projection,
            "umap": dict(umap or {}), "max_points": max_points, "analysis_seed": seed,
            "max_steps": max_steps,
        },
    }  # fmt: skip
    (out_dir / f"{name}.json").write_text(json.dumps(summary, indent=1))
    np.savez_compressed(
        out_dir / f"{name}.npz", z=data["z"], state=data["state"], episode=data["episode"], hidden=y
    )
    summary["files"] = [str(p) for p in files] + [
        str(out_dir / f"{name}.json"), str(out_dir / f"{name}.npz"),
    ]  # fmt: skip
    return summary


def run(cfg: DictConfig) -> float:
    """:func:`analyse` with the options of ``conf/latent.yaml``; prints and returns the probe R^2.

    Examples:
        >>> cfg = OmegaConf.load("conf/latent.yaml")
        >>> cfg.ckpt_path = "no/such/run"
        >>> run(cfg)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        FileNotFoundError: no checkpoint at ckpt_path='no/such/run'...
    """
    c = OmegaConf.to_container(cfg, resolve=True)
    summary = analyse(
        c["ckpt_path"], episodes=c["episodes"], max_steps=c["max_steps"], hidden=c["hidden"],
        context_key=c["context_key"], train_fraction=c["train_fraction"],
        ridge_alpha=c["ridge_alpha"], projection=c["projection"], umap=c["umap"],
        max_points=c["max_points"], seed=c["seed"], out_dir=c["out_dir"], name=c["name"],
    )  # fmt: skip
    if len(summary["r2"]) > 1:
        for key, value in summary["r2"].items():
            print(f"probe_r2[{key}]={value:.4f}")
    print(f"probe_r2={summary['probe_r2']:.4f}")
    print("wrote " + ", ".join(summary["files"]), file=sys.stderr)
    return summary["probe_r2"]


@hydra.main(version_base="1.3", config_path="../conf", config_name="latent")
def main(cfg: DictConfig) -> float:
    """The command line: ``python recipes/latent.py ckpt_path=<run or checkpoint> [key=value]``.

    Examples:
        From a shell (see the module docstring and ``conf/latent.yaml``)::

            python recipes/latent.py ckpt_path=outputs/Pendulum-P/gruode-sac/seed0_... episodes=10
    """
    return run(cfg)


if __name__ == "__main__":
    main()
