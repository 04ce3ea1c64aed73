"""From a recipe config (``conf/train.yaml`` and its groups) to builder arguments.

The config groups mirror the builders: ``env`` holds ``make_env``'s arguments,
``algo`` and ``encoder`` hold ``make_agent``'s; these functions only rename and
route them, and check what Hydra cannot (values, not keys).
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig, OmegaConf

from torchrl_gruode.agents import ALGOS
from torchrl_gruode.cores import CORES
from torchrl_gruode.envs import env_info
from torchrl_gruode.training.builders import task_name

__all__ = ["env_spec", "agent_kwargs", "to_dict"]


def to_dict(node) -> dict[str, Any]:
    """A plain dict of a config node (or of a dict).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> to_dict(OmegaConf.create({"a": {"b": 1}}))
        {'a': {'b': 1}}
    """
    if isinstance(node, DictConfig):
        return OmegaConf.to_container(node, resolve=True)
    return dict(node or {})


def env_spec(cfg, *, evaluation: bool = False) -> tuple[str, dict[str, Any]]:
    """``(name, options)`` for ``make_env``: the Oracle's ``-F`` task, frame stacking, meta eval tasks.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"env": {"name": "SemiCircle", "options": {}},
        ...                         "encoder": {"frame_stack": 1, "full_observation": True}})
        >>> env_spec(cfg, evaluation=True)
        ('SemiCircle-F', {'task_set': 'eval'})
    """
    name = task_name(cfg.env.name, full_observation=bool(cfg.encoder.full_observation))
    env_info(name)  # unknown names fail here, before anything is built
    options = to_dict(cfg.env.get("options"))
    if int(cfg.encoder.frame_stack) > 1:
        options["frame_stack"] = int(cfg.encoder.frame_stack)
    if evaluation and env_info(name)["meta"]:
        options["task_set"] = "eval"
    return name, options


def agent_kwargs(cfg) -> dict[str, Any]:
    """Keyword arguments of :func:`~torchrl_gruode.agents.make_agent` from ``algo``, ``encoder``, ``optim``.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.load("conf/encoder/gruode.yaml")
        >>> full = OmegaConf.create({"algo": {"name": "sac", "alpha_init": 0.2, "policy_delay": 1},
        ...                          "encoder": cfg, "optim": {"gamma": 0.99, "num_cells": [256, 256]},
        ...                          "device": "cpu"})
        >>> kw = agent_kwargs(full)
        >>> kw["algo"], kw["encoder"], kw["dt_key"], kw["alpha_init"]
        ('sac', 'gruode', None, 0.2)
    """
    algo, enc = cfg.algo, cfg.encoder
    if algo.name not in ALGOS:
        raise ValueError(f"unknown algo.name={algo.name!r}; choose one of {ALGOS}")
    if enc.core not in CORES:
        raise ValueError(f"unknown encoder.core={enc.core!r}; choose one of {CORES}")
    kwargs = dict(
        algo=algo.name,
        encoder=enc.core,
        shared_encoder=bool(enc.shared),
        inputs=enc.inputs,
        hidden_size=int(enc.hidden_size),
        context_size=int(enc.context_size),
        features=enc.features,
        method=enc.method,
        steps=int(enc.steps),
        dt=float(enc.dt),
        dt_key="dt" if (enc.use_env_dt or "d" in enc.inputs) else None,
        initial_state=enc.initial_state,
        burn_in=int(enc.burn_in),
        observation_embedding=int(enc.observation_embedding),
        action_embedding=int(enc.action_embedding),
        reward_embedding=int(enc.reward_embedding),
        kl_weight=float(enc.kl_weight),
        kl_prior=enc.kl_prior,
        kl_reduction=enc.kl_reduction,
        target_encoders=bool(enc.target_encoders),
        gamma=float(cfg.optim.gamma),
        num_cells=tuple(cfg.optim.num_cells),
        init=cfg.get("init", "torch"),
        device=cfg.get("device", "cpu"),
    )
    if algo.name == "sac":
        kwargs["alpha_init"] = float(algo.alpha_init)
    else:
        kwargs.update(
            exploration_noise=float(algo.exploration_noise),
            policy_noise=float(algo.policy_noise),
            noise_clip=float(algo.noise_clip),
        )
    return kwargs
