"""What a context knows: a linear (ridge) probe of hidden state, scored on held-out episodes.

* :func:`ridge_fit` / :func:`ridge_predict`: closed-form ridge regression on
  standardised features (intercept unpenalised); :func:`r2_score`: 1 - SSE / SST;
* :func:`split_episodes` and :func:`probe`: fit on a seeded share of the *episodes*,
  score on the others, so the probe is tested on trajectories it has not seen;
* controls (:func:`control_features`): what the same probe gets without a learned
  memory, from the observation stream alone: the current observation o_t (the input of
  a memoryless encoder; probing an ``mlp`` run's context is the memoryless-context
  control), a one-step finite difference o_t - o_{t-1}, the pair [o_t, o_{t-1}], and on
  the angle-only Pendulum the wrapped difference of the angle atan2(sin, cos);
  :func:`probe_features` scores several feature sets on one split;
* the hidden quantities of a task (:func:`hidden_names`, :func:`hidden_values`).

Examples:
    >>> rng = np.random.default_rng(0)
    >>> z = rng.normal(size=(300, 4)); y = z[:, :1] * 2.0 + 1.0
    >>> out = probe(z, y, np.repeat(np.arange(6), 50), alpha=1e-6)
    >>> round(out["r2"][0], 6)
    1.0
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "STATE_NAMES",
    "control_features",
    "hidden_names",
    "hidden_values",
    "lag",
    "probe",
    "probe_features",
    "probe_rollouts",
    "quantity_label",
    "r2_score",
    "ridge_fit",
    "ridge_predict",
    "split_episodes",
    "state_names",
]

#: Quantities computed from a pendulum's state rather than read from it: ``theta`` =
#: atan2(sin, cos), and ``theta_from_start`` (the paper's Fig. 3b, "angle difference from
#: the initial position"): the angle unwrapped along the episode, minus its first value.
DERIVED_PENDULUM = ("theta", "theta_from_start")

#: Words for the quantities' names, for figure labels and table headers.
QUANTITY_LABELS: dict[str, str] = {
    "cos_theta": "cos of the angle",
    "sin_theta": "sin of the angle",
    "theta": "angle",
    "theta_dot": "angular velocity",
    "theta_from_start": "angle from the start",
    "x": "cart position",
    "x_dot": "cart velocity",
    "y": "y position",
    "rollout_flag": "rollout flag",
    "goal_x": "goal x",
    "goal_y": "goal y",
    "wind_x": "wind x",
    "wind_y": "wind y",
}


def quantity_label(name: str) -> str:
    """Words for a probed quantity (the name itself where none are known).

    Examples:
        >>> quantity_label("theta_dot"), quantity_label("s7")
        ('angular velocity', 's7')
    """
    return QUANTITY_LABELS.get(name, name)


#: Names of the full-observation entries of the classic systems.
STATE_NAMES: dict[str, tuple[str, ...]] = {
    "Pendulum": ("cos_theta", "sin_theta", "theta_dot"),
    "CartPole": ("x", "x_dot", "theta", "theta_dot"),
    "SemiCircle": ("x", "y", "rollout_flag", "goal_x", "goal_y"),
    "Wind": ("x", "y", "wind_x", "wind_y"),
}


# --------------------------------------------------------------------------- ridge
def ridge_fit(x: np.ndarray, y: np.ndarray, alpha: float = 1.0) -> dict[str, np.ndarray]:
    """Closed-form ridge regression ``y ~ x`` on standardised features, intercept unpenalised.

    Args:
        x: ``[N, D]`` features.
        y: ``[N]`` or ``[N, K]`` targets.
        alpha: the L2 penalty on the weights of the standardised features (>= 0).

    Returns:
        The fitted parameters, for :func:`ridge_predict`.

    Examples:
        >>> x = np.arange(10.0)[:, None]
        >>> model = ridge_fit(x, 2 * x[:, 0] + 1, alpha=0.0)
        >>> ridge_predict(model, np.array([[20.0]])).round(6).tolist()
        [41.0]
    """
    if not alpha >= 0:
        raise ValueError(f"alpha must be >= 0, got alpha={alpha!r}")
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 2 or len(x) != len(y):
        raise ValueError(f"x must be [N, D] and y [N] or [N, K], got {x.shape} and {y.shape}")
    mean, std = x.mean(0), x.std(0)
    std = np.where(std > 1e-12, std, 1.0)
    xs = (x - mean) / std
    y_mean = y.mean(0)
    gram = xs.T @ xs + alpha * np.eye(x.shape[1])
    weight = np.linalg.lstsq(gram, xs.T @ (y - y_mean), rcond=None)[0]
    return {"mean": mean, "std": std, "weight": weight, "bias": y_mean}


def ridge_predict(model: Mapping[str, np.ndarray], x: np.ndarray) -> np.ndarray:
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


# --------------------------------------------------------------------------- probe
def split_episodes(
    n_episodes: int, train_fraction: float = 0.7, seed: int = 0
) -> tuple[list[int], list[int]]:
    """A seeded split of episode indices into train and held-out (each at least one).

    Examples:
        >>> train, test = split_episodes(10, 0.7, seed=0)
        >>> len(train), len(test), sorted(train + test) == list(range(10))
        (7, 3, True)
    """
    if n_episodes < 2:
        raise ValueError(f"the probe needs at least 2 episodes (one held out), got {n_episodes}")
    if not 0.0 < train_fraction < 1.0:
        raise ValueError(f"train_fraction must be in (0, 1), got {train_fraction!r}")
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
        z: ``[N, C]`` features (contexts, or a control's features).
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
    z = np.asarray(z, dtype=np.float64).reshape(len(z), -1)
    episode = np.asarray(episode)
    if not len(z) == len(y) == len(episode):
        raise ValueError(
            f"z, y and episode need one row per step, got {len(z)}, {len(y)}, {len(episode)}"
        )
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


def probe_features(
    features: Mapping[str, np.ndarray],
    y: np.ndarray,
    episode: np.ndarray,
    **kwargs: Any,
) -> dict[str, list[float]]:
    """Held-out R² (one per column of ``y``) of :func:`probe` on each feature set, one split.

    Examples:
        >>> rng = np.random.default_rng(1)
        >>> x = rng.normal(size=(200, 2)); y = x[:, :1]
        >>> out = probe_features({"x": x, "noise": rng.normal(size=(200, 2))}, y,
        ...                      np.repeat(np.arange(4), 50), alpha=1e-6)
        >>> round(out["x"][0], 6), bool(out["noise"][0] < 0.1)
        (1.0, True)
    """
    return {name: probe(x, y, episode, **kwargs)["r2"] for name, x in features.items()}


def probe_rollouts(
    data: Mapping[str, Any],
    task: str,
    hidden: str | int | Sequence[str | int] | None = None,
    *,
    controls: bool = True,
    train_fraction: float = 0.7,
    alpha: float = 1.0,
    seed: int = 0,
) -> dict[str, Any]:
    """The probe of recorded contexts and, on the same split, of the controls.

    Args:
        data: :func:`~torchrl_gruode.analysis.rollouts.collect`'s output (``z``, ``state``,
            ``observation``, ``previous_action``, ``reward``, ``episode``).
        task: the env name; hidden: the quantities (:func:`hidden_names`).

    Returns:
        ``hidden`` (names), ``y`` (their values), ``result`` (:func:`probe` on ``z``),
        ``r2`` / ``r2_train`` (name -> R²), ``probe_r2`` (the mean of the finite held-out
        R²), ``controls`` (control -> name -> held-out R²; empty with ``controls=False``).

    Examples:
        >>> rng = np.random.default_rng(0)
        >>> theta = rng.uniform(-3, 3, size=(400, 1)); dot = rng.normal(size=(400, 1))
        >>> data = {"z": np.concatenate([dot, rng.normal(size=(400, 2))], -1),
        ...         "state": np.concatenate([np.cos(theta), np.sin(theta), dot], -1),
        ...         "observation": np.concatenate([np.cos(theta), np.sin(theta)], -1),
        ...         "previous_action": np.zeros((400, 1)), "reward": np.zeros((400, 1)),
        ...         "episode": np.repeat(np.arange(4), 100)}
        >>> out = probe_rollouts(data, "Pendulum-P", alpha=1e-6)
        >>> out["hidden"], round(out["probe_r2"], 6), bool(out["controls"]["o_t"]["theta_dot"] < 0.1)
        (['theta_dot'], 1.0, True)
    """
    names = hidden_names(task, hidden)
    y = hidden_values(np.asarray(data["state"]), task, names, episode=np.asarray(data["episode"]))
    split = {"train_fraction": train_fraction, "alpha": alpha, "seed": seed}
    result = probe(data["z"], y, data["episode"], **split)
    found: dict[str, list[float]] = {}
    if controls:
        features = control_features(
            data["observation"], data["episode"], task=task,
            previous_action=data.get("previous_action"), reward=data.get("reward"),
        )  # fmt: skip
        found = probe_features(features, y, data["episode"], **split)
    r2 = {k: float(v) for k, v in zip(names, result["r2"])}
    finite = [v for v in r2.values() if np.isfinite(v)]
    return {
        "hidden": names,
        "y": y,
        "result": result,
        "r2": r2,
        "r2_train": {k: float(v) for k, v in zip(names, result["r2_train"])},
        "probe_r2": float(np.mean(finite)) if finite else float("nan"),
        "controls": {c: {k: float(v) for k, v in zip(names, r)} for c, r in found.items()},
    }


# --------------------------------------------------------------------------- controls
def lag(x: np.ndarray, episode: np.ndarray, *, fill: str = "repeat") -> np.ndarray:
    """``x`` one step back within each episode: row t gets row t-1 of its episode.

    At an episode's first step the row is ``x_t`` itself (``fill="repeat"``: a zero
    finite difference) or zeros (``fill="zero"``: no previous action or reward yet).

    Examples:
        >>> x = np.array([[1.0], [2.0], [3.0], [10.0], [20.0]])
        >>> ep = np.array([0, 0, 0, 1, 1])
        >>> lag(x, ep)[:, 0].tolist(), lag(x, ep, fill="zero")[:, 0].tolist()
        ([1.0, 1.0, 2.0, 10.0, 10.0], [0.0, 1.0, 2.0, 0.0, 10.0])
    """
    if fill not in ("repeat", "zero"):
        raise ValueError(f"fill must be 'repeat' or 'zero', got fill={fill!r}")
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    episode = np.asarray(episode)
    out = np.empty_like(x)
    out[1:] = x[:-1]
    first = np.ones(len(x), dtype=bool)
    first[1:] = episode[1:] != episode[:-1]
    out[first] = x[first] if fill == "repeat" else 0.0
    return out


def control_features(
    observation: np.ndarray,
    episode: np.ndarray,
    *,
    task: str | None = None,
    previous_action: np.ndarray | None = None,
    reward: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Feature sets a probe can use without a learned memory, from the observation stream.

    * ``"o_t"``: the current observation;
    * ``"o_t - o_(t-1)"``: its one-step finite difference;
    * ``"[o_t, o_(t-1)]"``: the two last observations;
    * ``"[o_t, a_(t-1), r_t]"``: a memoryless encoder's inputs (when ``previous_action``
      and ``reward``, the action before and the reward on arriving at step t, are given);
    * ``"dtheta_t"`` on a Pendulum task observing ``(cos, sin)`` (``task`` given): the
      wrapped one-step difference of the angle atan2(sin, cos).

    Examples:
        >>> theta = np.array([0.0, 0.1, 0.3, 3.1, -3.1])
        >>> obs = np.stack([np.cos(theta), np.sin(theta)], -1); ep = np.zeros(5, int)
        >>> feats = control_features(obs, ep, task="Pendulum-P")
        >>> sorted(feats), feats["dtheta_t"][:, 0].round(4).tolist()
        (['[o_t, o_(t-1)]', 'dtheta_t', 'o_t', 'o_t - o_(t-1)'], [0.0, 0.1, 0.2, 2.8, 0.0832])
    """
    obs = np.asarray(observation, dtype=np.float64).reshape(len(observation), -1)
    prev = lag(obs, episode)
    out = {"o_t": obs, "o_t - o_(t-1)": obs - prev, "[o_t, o_(t-1)]": np.concatenate(
        [obs, prev], -1)}  # fmt: skip
    if previous_action is not None and reward is not None:
        a = np.asarray(previous_action, dtype=np.float64).reshape(len(obs), -1)
        r = np.asarray(reward, dtype=np.float64).reshape(len(obs), -1)
        out["[o_t, a_(t-1), r_t]"] = np.concatenate([obs, a, r], -1)
    if task is not None and obs.shape[1] == 2 and _angle_only_pendulum(task):
        angle = np.arctan2(obs[:, 1], obs[:, 0])[:, None]
        diff = angle - lag(angle, episode)
        out["dtheta_t"] = (diff + np.pi) % (2 * np.pi) - np.pi
    return out


def _angle_only_pendulum(task: str) -> bool:
    from torchrl_gruode.envs import env_info

    info = env_info(task.removesuffix("-irregular"))
    return info["system"] == "Pendulum" and tuple(info["observed_indices"]) == (0, 1)


# --------------------------------------------------------------------------- hidden state
def state_names(task: str) -> list[str]:
    """Names of the full observation's entries of ``task`` (``s<i>`` where unnamed).

    Examples:
        >>> state_names("Pendulum-P")
        ['cos_theta', 'sin_theta', 'theta_dot']
        >>> state_names("SemiCircle")
        ['x', 'y', 'rollout_flag', 'goal_x', 'goal_y']
        >>> len(state_names("HalfCheetahDir"))  # 17 + the torso's (x, y, z), the flag, the direction
        22
    """
    from torchrl_gruode.envs import env_info

    info = env_info(task)
    return list(STATE_NAMES.get(info["system"], [f"s{i}" for i in range(info["state_dim"])]))


def hidden_names(task: str, hidden: str | int | Sequence[str | int] | None = None) -> list[str]:
    """The hidden quantities to probe, as names.

    The default is the task's first unobserved entry of the full observation
    (Pendulum-P: ``theta_dot``, CartPole-P: ``x_dot``, CartPole-V: ``x``), except on
    Pendulum-V, where it is the angle ``theta`` = atan2(sin, cos) (its first unobserved
    entry is ``cos_theta``). Names or integer indices may be given.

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
    from torchrl_gruode.envs import env_info

    names = state_names(task)
    info = env_info(task)
    if hidden is None:
        if info["system"] == "Pendulum" and tuple(info["observed_indices"]) == (2,):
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
            if not 0 <= int(h) < len(names):
                raise ValueError(f"hidden index {h} out of range for {task}: 0..{len(names) - 1}")
            out.append(names[int(h)])
        elif h in names or (h in DERIVED_PENDULUM and info["system"] == "Pendulum"):
            out.append(h)
        else:
            raise ValueError(
                f"unknown hidden quantity {h!r} for {task}; choose from {names} or an index"
            )
    return out


def hidden_values(
    states: np.ndarray, task: str, names: Sequence[str], episode: np.ndarray | None = None
) -> np.ndarray:
    """The quantities ``names`` of full observations ``states [N, state_dim]``: ``[N, len(names)]``.

    ``theta_from_start`` needs ``episode`` (``[N]``, the episode of each row, rows of an
    episode in time order): it is the angle unwrapped along each episode minus its first
    value, so it passes +-pi without a jump.

    Examples:
        >>> s = np.array([[0.0, 1.0, 2.5]])  # cos, sin, theta_dot
        >>> hidden_values(s, "Pendulum-V", ["theta", "theta_dot"]).round(4).tolist()
        [[1.5708, 2.5]]
        >>> th = np.array([3.0, -3.0, -2.5, 0.0])  # 3.0 -> -3.0 is +0.28 rad across pi
        >>> s = np.stack([np.cos(th), np.sin(th), np.zeros(4)], -1)
        >>> hidden_values(s, "Pendulum-P", ["theta_from_start"], episode=np.array([0, 0, 0, 1])).round(3).ravel().tolist()
        [0.0, 0.283, 0.783, 0.0]
    """
    all_names = state_names(task)
    cols = []
    for name in names:
        if name == "theta" and "cos_theta" in all_names:
            cols.append(np.arctan2(states[:, 1], states[:, 0]))
        elif name == "theta_from_start" and "cos_theta" in all_names:
            if episode is None:
                raise ValueError("theta_from_start needs the episode of each row (episode=...)")
            theta = np.arctan2(states[:, 1], states[:, 0])
            episode = np.asarray(episode)
            out = np.empty_like(theta)
            for e in np.unique(episode):
                rows = np.flatnonzero(episode == e)
                unwrapped = np.unwrap(theta[rows])
                out[rows] = unwrapped - unwrapped[0]
            cols.append(out)
        else:
            cols.append(states[:, all_names.index(name)])
    return np.stack(cols, axis=-1).astype(np.float64)
