"""Rebuild a trained agent (and its evaluation env) from a checkpoint, for the analysis recipes."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from torchrl_gruode.agents import Agent, make_agent
from torchrl_gruode.training.builders import make_task_env
from torchrl_gruode.training.checkpoint import (
    CheckpointError,
    _save_file,
    latest_checkpoint,
    list_checkpoints,
    safe_load,
)
from torchrl_gruode.training.config import agent_kwargs, env_spec
from torchrl_gruode.training.on_policy import make_trial_env

__all__ = ["find_checkpoint", "read_state", "load_agent", "episodes_per_trial", "export_weights"]


def find_checkpoint(path: str | Path) -> Path:
    """The ``state.pt`` of a run folder, a ``checkpoints`` folder, a checkpoint folder or the file itself.

    Examples:
        >>> import tempfile
        >>> find_checkpoint(tempfile.mkdtemp())  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        FileNotFoundError: no checkpoint at ckpt_path=...
    """
    path = Path(path)
    if path.is_file():
        return path
    if (path / "state.pt").is_file():
        return path / "state.pt"
    for root in (path / "checkpoints", path):
        if (root / "latest").is_file() or list_checkpoints(root):
            latest = latest_checkpoint(root)
            if latest is not None and (latest / "state.pt").is_file():
                return latest / "state.pt"
            kept = [p / "state.pt" for p in reversed(list_checkpoints(root)) if (p / "state.pt").is_file()]
            if kept:
                warnings.warn(
                    f"the checkpoint pointer {root / 'latest'} names {latest}, which has no "
                    f"state.pt; using the newest kept checkpoint {kept[0].parent} instead",
                    stacklevel=2,
                )
                return kept[0]
    raise FileNotFoundError(
        f"no checkpoint at ckpt_path={str(path)!r}: expected a run folder (with "
        "checkpoints/latest), a checkpoints folder, a checkpoint folder or a state.pt"
    )


def read_state(state_path: str | Path) -> dict[str, Any]:
    """A checkpoint's ``state.pt``, read with ``weights_only=True`` (a file that would run code is refused).

    Raises:
        CheckpointError: missing, empty, truncated, garbage or refused, or without a config.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "state.pt"
        >>> _ = path.write_bytes(b"garbage")
        >>> read_state(path)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchrl_gruode.training.checkpoint.CheckpointError: cannot read checkpoint file ...: it is truncated, corrupt or not a plain-tensor checkpoint ...
    """
    state = safe_load(Path(state_path), "checkpoint file")
    if not isinstance(state, dict) or not isinstance(state.get("config"), dict) or "loss" not in state:
        raise CheckpointError(f"{state_path} is not a training checkpoint (no 'config' and 'loss' entries)")
    return state


def load_agent(
    state_path: str | Path, *, seed: int = 0, evaluation: bool = True, **env_options: Any
) -> tuple[Agent, Any, Any, dict]:
    """``(agent, env, config, state)`` of a checkpoint: its agent and a fresh env with the primers.

    The env is the run's evaluation env (held-out tasks on meta-RL) unless
    ``evaluation=False``; ``env_options`` go to ``make_env`` on top of the run's
    (e.g. ``expose_state=True``, ``task_index=3``). A run whose episodes were trials of
    several env episodes (RL2's ``algo.episodes_per_trial > 1``) gets the same trial env
    (:func:`~torchrl_gruode.training.on_policy.make_trial_env`), so an evaluation episode
    is a whole trial, as in the run's own evaluations.

    Examples:
        >>> import tempfile, torch
        >>> from hydra import compose, initialize_config_dir
        >>> with initialize_config_dir(config_dir=str(Path("conf").resolve()), version_base="1.3"):
        ...     cfg = compose("train", overrides=["env=Pendulum-P", "encoder.hidden_size=8"])
        >>> env = make_task_env("Pendulum-P", seed=0)
        >>> agent = make_agent(2, 1, action_spec=env.action_spec, **agent_kwargs(cfg))
        >>> path = Path(tempfile.mkdtemp()) / "state.pt"
        >>> torch.save({"loss": agent.loss.state_dict(), "frames": 0,
        ...             "config": OmegaConf.to_container(cfg, resolve=True)}, path)
        >>> loaded, env, cfg, state = load_agent(path, expose_state=True)
        >>> all(torch.equal(a, b) for a, b in zip(agent.loss.parameters(), loaded.loss.parameters()))
        True
        >>> env.reset()["state"].shape
        torch.Size([3])
    """
    state = read_state(state_path)
    cfg = OmegaConf.create(state["config"])
    cfg.device = "cpu"
    name, options = env_spec(cfg, evaluation=evaluation)
    options.update(env_options)
    trial = episodes_per_trial(cfg)
    if trial > 1:
        env = make_trial_env(name, seed=seed, episodes_per_trial=trial, **options)
    else:
        env = make_task_env(name, seed=seed, **options)
    agent = make_agent(
        env.observation_spec["observation"].shape[-1],
        env.action_spec.shape[-1],
        action_spec=env.action_spec,
        **agent_kwargs(cfg),
    )
    agent.loss.load_state_dict(state["loss"])
    agent.loss.eval()
    for primer in agent.primers:
        env.append_transform(primer.clone())
    return agent, env, cfg, state


def episodes_per_trial(cfg) -> int:
    """Env episodes per episode of the run: ``algo.episodes_per_trial`` (RL2's trials), else 1.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> episodes_per_trial(OmegaConf.create({"algo": {"name": "rl2", "episodes_per_trial": 3}}))
        3
        >>> episodes_per_trial(OmegaConf.create({"algo": {"name": "sac"}}))
        1
    """
    return int(OmegaConf.select(cfg, "algo.episodes_per_trial", default=1) or 1)


#: What :func:`export_weights` keeps of a checkpoint: what :func:`load_agent` reads.
WEIGHTS_KEYS = ("loss", "frames", "config")


def export_weights(path: str | Path, dest: str | Path) -> Path:
    """Write ``dest/state.pt``: the weights, frame count and config of a checkpoint, nothing else.

    A training checkpoint also holds the optimisers' state, the collector's, the RNG streams
    and, beside it, the replay buffer: what a resume needs, several times what an analysis
    needs. The exported file is what :func:`load_agent` (and so ``recipes/latent.py`` and
    ``recipes/evaluate.py``) reads, small enough to commit beside a run's results so that
    the figures made from trained agents can be remade on a fresh clone
    (``docs/results/park.sh keep``). ``path``: anything :func:`find_checkpoint` takes.

    Examples:
        >>> import tempfile, torch
        >>> src, dest = Path(tempfile.mkdtemp()), Path(tempfile.mkdtemp()) / "weights"
        >>> torch.save({"loss": {"w": torch.ones(2)}, "frames": 7, "config": {"seed": 0},
        ...             "optimizer": {"state": torch.zeros(1000)}}, src / "state.pt")
        >>> out = export_weights(src, dest)
        >>> sorted(read_state(out)), out.relative_to(dest).as_posix()
        (['config', 'frames', 'loss'], 'state.pt')
    """
    state = read_state(find_checkpoint(path))
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    out = dest / "state.pt"
    tmp = dest / "state.pt.tmp"
    _save_file({k: state[k] for k in WEIGHTS_KEYS if k in state}, tmp)
    tmp.replace(out)
    return out
