"""Rebuild a trained agent (and its evaluation env) from a checkpoint, for the analysis recipes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from torchrl_gruode.agents import Agent, make_agent
from torchrl_gruode.training.builders import make_task_env
from torchrl_gruode.training.checkpoint import latest_checkpoint
from torchrl_gruode.training.config import agent_kwargs, env_spec

__all__ = ["find_checkpoint", "load_agent"]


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
        if (root / "latest").is_file():
            return latest_checkpoint(root) / "state.pt"
    raise FileNotFoundError(
        f"no checkpoint at ckpt_path={str(path)!r}: expected a run folder (with "
        "checkpoints/latest), a checkpoints folder, a checkpoint folder or a state.pt"
    )


def load_agent(
    state_path: str | Path, *, seed: int = 0, evaluation: bool = True, **env_options: Any
) -> tuple[Agent, Any, Any, dict]:
    """``(agent, env, config, state)`` of a checkpoint: its agent and a fresh env with the primers.

    The env is the run's evaluation env (held-out tasks on meta-RL) unless
    ``evaluation=False``; ``env_options`` go to ``make_env`` on top of the run's
    (e.g. ``expose_state=True``, ``task_index=3``).

    Examples:
        >>> import tempfile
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
    state = torch.load(state_path, weights_only=False, map_location="cpu")
    cfg = OmegaConf.create(state["config"])
    cfg.device = "cpu"
    name, options = env_spec(cfg, evaluation=evaluation)
    options.update(env_options)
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
