"""Evaluate a trained (or untrained) agent from a checkpoint.

    python recipes/evaluate.py ckpt_path=outputs/Pendulum-V/gruode-sac/seed0_... episodes=10

Rebuilds the env and the agent from the configuration stored in the checkpoint,
runs ``episodes`` deterministic episodes at batch size 1 (the recurrent state
starts at zero every episode; on meta-RL tasks a task's rollouts share one
episode, so the state is carried across them; ``all_tasks=true`` plays every
held-out task once), prints the mean and std of the return and writes them,
with the package versions and exact env ids, to ``evaluation.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_gruode.agents import make_agent
from torchrl_gruode.envs import env_info
from torchrl_gruode.envs.meta import half_cheetah_dir_task_set, semicircle_task_set, wind_task_set
from torchrl_gruode.training import evaluate, make_task_env
from torchrl_gruode.training.checkpoint import latest_checkpoint
from torchrl_gruode.training.config import agent_kwargs, env_spec
from torchrl_gruode.training.run_info import package_versions

TASK_SETS = {"SemiCircle": semicircle_task_set, "Wind": wind_task_set, "HalfCheetahDir": half_cheetah_dir_task_set}


def find_checkpoint(path: str | Path) -> Path:
    """The checkpoint folder for a run folder, a ``checkpoints`` folder or a checkpoint folder."""
    path = Path(path)
    if (path / "state.pt").exists():
        return path
    for root in (path / "checkpoints", path):
        found = latest_checkpoint(root) if root.exists() else None
        if found is not None:
            return found
    raise FileNotFoundError(
        f"no checkpoint at ckpt_path={str(path)!r}: expected a run folder (with checkpoints/latest) "
        "or a checkpoint folder (with state.pt)"
    )


def load_agent(ckpt: Path, **env_options):
    """The agent of a checkpoint, its config, and a fresh env with its primers."""
    state = torch.load(ckpt / "state.pt", weights_only=False)
    cfg = OmegaConf.create(state["config"])
    name, options = env_spec(cfg, evaluation=True)
    options.update(env_options)
    env = make_task_env(name, seed=0, **options)
    agent = make_agent(
        env.observation_spec["observation"].shape[-1],
        env.action_spec.shape[-1],
        action_spec=env.action_spec,
        **agent_kwargs(cfg),
    )
    agent.loss.load_state_dict(state["loss"])
    for primer in agent.primers:
        env.append_transform(primer.clone())
    return agent, cfg, env, name, options


def run(cfg: DictConfig) -> dict:
    ckpt = find_checkpoint(cfg.ckpt_path)
    state_cfg = OmegaConf.create(torch.load(ckpt / "state.pt", weights_only=False)["config"])
    base = state_cfg.env.name.removesuffix("-F")
    meta = env_info(env_spec(state_cfg)[0])["meta"]
    overrides = {"task_set": cfg.task_set} if meta else {}
    if meta and cfg.all_tasks:
        n_tasks = len(TASK_SETS[base](cfg.task_set))
        returns, names = [], []
        for index in range(n_tasks):
            agent, _, env, name, options = load_agent(ckpt, **overrides, task_index=index)
            env.set_seed(cfg.seed + index)
            returns += evaluate(agent.policy, env, episodes=1, max_steps=env_info(name)["max_steps"],
                                deterministic=cfg.deterministic)  # fmt: skip
            names.append(name)
    else:
        agent, _, env, name, options = load_agent(ckpt, **overrides)
        env.set_seed(cfg.seed)
        returns = evaluate(agent.policy, env, episodes=cfg.episodes,
                           max_steps=env_info(name)["max_steps"], deterministic=cfg.deterministic)  # fmt: skip
    values = torch.tensor(returns)
    result = {
        "checkpoint": str(ckpt),
        "env_id": name,
        "env_options": options,
        "episodes": len(returns),
        "mean": values.mean().item(),
        "std": values.std(unbiased=False).item(),
        "returns": returns,
        "versions": package_versions(),
    }
    out = Path(cfg.out) if cfg.out else ckpt / "evaluation.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"{name}: return {result['mean']:.2f} +- {result['std']:.2f} over {len(returns)} episodes")
    print(f"wrote {out}")
    return result


@hydra.main(version_base="1.3", config_path="../conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
