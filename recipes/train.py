"""Train a context-encoder agent (GRU-ODE by default) with SAC or TD3.

    python recipes/train.py env=WalkerBLT-P experiment=pybullet
    python recipes/train.py -m seed=0,1,2 encoder=gruode,gru env=Pendulum-V
    python recipes/train.py resume=true hydra.run.dir=<an earlier run folder>   # or resume=auto

Reads top to bottom: config checks, buffer and resumed checkpoint, env, agent
(encoders, heads, loss), optimiser, collector, then the loop: collect, store,
update, evaluate, checkpoint. Non-finite values stop the run (training/guard.py);
SIGINT/SIGTERM stop it after the current update with a checkpoint (training/signals.py).
"""

from __future__ import annotations

import functools
import json
import sys
import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector
from tqdm import tqdm

from torchrl_gruode.agents import make_agent
from torchrl_gruode.envs import env_info
from torchrl_gruode.training import (
    Updater,
    evaluate,
    make_logger,
    make_optimizer,
    make_replay_buffer,
    make_task_env,
    save_checkpoint,
    stored_keys,
)
from torchrl_gruode.training.checkpoint import rng_state, set_rng_state
from torchrl_gruode.training.config import agent_kwargs, env_spec
from torchrl_gruode.training.guard import NonFiniteGuard
from torchrl_gruode.training.resume import keep_learning_rates, resume_checkpoint, truncate_logs
from torchrl_gruode.training.run_info import write_run_info
from torchrl_gruode.training.signals import Interrupted, StopOnSignal
from torchrl_gruode.training.validate import validate_config


def train(cfg: DictConfig, run_dir: str | Path) -> dict:
    """Run one training run described by ``cfg`` in ``run_dir``; returns a summary.

    The summary (also written to ``summary.json``) holds the frame and update
    counts, the final evaluation and the history of evaluations and logged losses.

    Examples:
        >>> import logging, tempfile
        >>> from hydra import compose, initialize_config_dir
        >>> logging.getLogger("torchrl").setLevel(logging.WARNING)
        >>> with initialize_config_dir(config_dir=str(Path("conf").resolve()), version_base="1.3"):
        ...     cfg = compose("train", overrides=[
        ...         "frames.total=200", "frames.init_random=100", "frames.per_batch=100",
        ...         "updates_per_frame=0.02", "buffer.num_slices=2", "buffer.slice_len=4",
        ...         "buffer.size=1000", "eval.episodes=1", "progress=false"])
        >>> train(cfg, tempfile.mkdtemp())["frames"]
        200
    """
    validate_config(cfg)  # ranges, before anything is built
    run_dir, ckpt_dir = Path(run_dir), Path(run_dir) / "checkpoints"
    env_name, env_options = env_spec(cfg)
    eval_name, eval_options = env_spec(cfg, evaluation=True)
    buffer = make_replay_buffer(
        size=cfg.buffer.size, num_slices=cfg.buffer.num_slices, slice_len=cfg.buffer.slice_len,
        burn_in=cfg.encoder.burn_in, max_episode_steps=env_info(env_name)["max_steps"],
    )  # fmt: skip
    # --- resume: the checkpoint is read and its config compared before any env is built
    state = resume_checkpoint(cfg, ckpt_dir, buffer)  # None: a fresh start
    torch.manual_seed(cfg.seed)

    # --- env and agent (bad names and values fail here, before any training)
    env = make_task_env(env_name, seed=cfg.seed, **env_options)
    obs_size = env.observation_spec["observation"].shape[-1]
    act_size = env.action_spec.shape[-1]
    agent = make_agent(obs_size, act_size, action_spec=env.action_spec, **agent_kwargs(cfg))
    for primer in agent.primers:
        env.append_transform(primer.clone())
    eval_env = make_task_env(eval_name, seed=cfg.seed + 10_000, agent=agent, **eval_options)
    max_steps = env_info(eval_name)["max_steps"]
    write_run_info(run_dir, cfg, env_ids={"train": env_name, "eval": eval_name}, options=env_options)

    # --- optimiser, update step (guarded against non-finite values), logger
    guard = NonFiniteGuard(skip=cfg.guard.skip_nonfinite)
    guard.watch(agent.loss)
    keys = stored_keys(agent)
    optimizer = make_optimizer(
        agent, lr=cfg.optim.lr, encoder_lr=cfg.optim.encoder_lr, alpha_lr=cfg.optim.alpha_lr
    )
    guard.watch_optimizer(optimizer)
    updater = Updater(
        agent, optimizer, tau=cfg.optim.tau, grad_clip=cfg.optim.grad_clip,
        policy_delay=cfg.algo.policy_delay, compile=cfg.compile,
        precision=cfg.get("precision", "fp32"),
    )  # fmt: skip

    frames, last_eval, last_ckpt = 0, 0, 0
    history = {"eval": [], "losses": []}
    if state is not None:
        agent.loss.load_state_dict(state["loss"])
        for name, (old, new) in keep_learning_rates(optimizer, state["optimizer"]).items():
            print(f"learning rate of {name}: {old} (checkpoint) -> {new} (config)")
        frames, last_eval, last_ckpt = state["frames"], state["last_eval"], state["last_ckpt"]
        updater.num_updates = state["updates"]
        history = state["history"]
        set_rng_state(state["rng"])
        print(f"resumed at {frames} frames, {updater.num_updates} updates")
    final_eval_again = frames >= cfg.frames.total and (not history["eval"] or last_eval != frames)
    # rows logged after the checkpoint are logged again: cut them (no duplicates)
    truncate_logs(run_dir / "logs", frames, redo=("scalars/eval/",) if final_eval_again else ())
    logger = make_logger(cfg.logger.backend, run_dir, "logs", **_logger_options(cfg))
    env.set_seed(cfg.seed + frames)

    # --- collector: random actions first, then the policy
    if frames < cfg.frames.total:
        collector = Collector(
            env, agent.exploration_policy,
            frames_per_batch=cfg.frames.per_batch, total_frames=cfg.frames.total,
            init_random_frames=cfg.frames.init_random, compact_obs=True,
        )  # fmt: skip
        if state is not None:  # its frame count and trajectory ids (new ones for new episodes)
            collector.load_state_dict(state["collector"])
        bar = tqdm(total=int(cfg.frames.total), initial=frames, disable=not cfg.progress, file=sys.stdout)
        start, start_frames, start_updates = time.perf_counter(), frames, updater.num_updates
        last_return = float("nan")
        save = functools.partial(_checkpoint, ckpt_dir, cfg, agent, optimizer, updater, buffer, collector,
                                 guard=guard)  # fmt: skip
        with StopOnSignal() as stop:
            for data in collector:
                frames += data.numel()
                buffer.extend(data.select(*keys, strict=False))
                done = data.get(("next", "done")).squeeze(-1)
                if done.any():
                    # compact_obs drops ("next", "episode_reward"): add the last reward back
                    episode_returns = (data.get("episode_reward") + data.get(("next", "reward")))[done]
                    last_return = float(episode_returns[-1])
                    _log(logger, {"train/episode_return": episode_returns.mean()}, frames)

                guard.frames = frames
                if frames >= cfg.frames.init_random:
                    n_updates = round(data.numel() * cfg.updates_per_frame)
                    for _ in range(n_updates):
                        if stop.requested:
                            break
                        metrics = guard.step(updater.step, buffer.sample())  # None: skipped
                        if metrics is not None and updater.num_updates % cfg.log_every_updates == 0:
                            _log(logger, {f"train/{k}": v for k, v in metrics.items()}, frames)
                            history["losses"].append({k: float(v) for k, v in metrics.items()})
                if stop.requested:  # SIGINT/SIGTERM: checkpoint what was done, then exit 130/143
                    path = save({"frames": frames, "last_eval": last_eval, "last_ckpt": frames}, history)
                    print(f"stopped at {frames} frames, {updater.num_updates} updates: checkpoint {path}")
                    collector.shutdown()
                    raise Interrupted(stop.signum)

                if frames - last_eval >= cfg.eval.every_frames:
                    last_eval = frames
                    history["eval"].append(_evaluate(agent, eval_env, cfg, max_steps, logger, frames))
                if frames - last_ckpt >= cfg.checkpoint.every_frames or frames >= cfg.frames.total:
                    last_ckpt = frames
                    save({"frames": frames, "last_eval": last_eval, "last_ckpt": last_ckpt}, history)
                    if frames < cfg.frames.total:
                        # A fresh, seeded episode after each checkpoint, so that a resumed run
                        # (which cannot restore the env's runtime state) replays exactly.
                        env.set_seed(cfg.seed + frames)
                        collector.reset()

                elapsed = time.perf_counter() - start
                bar.update(data.numel())
                bar.set_postfix(
                    fps=f"{(frames - start_frames) / elapsed:.0f}",
                    ups=f"{(updater.num_updates - start_updates) / elapsed:.1f}",
                    ret=f"{last_return:.1f}",
                    eval=f"{history['eval'][-1]['mean']:.1f}" if history["eval"] else "-",
                )
        collector.shutdown()
        bar.close()
    if not history["eval"] or last_eval != frames:
        history["eval"].append(_evaluate(agent, eval_env, cfg, max_steps, logger, frames))
    summary = {"frames": frames, "updates": updater.num_updates, "final_eval": history["eval"][-1]}
    (run_dir / "summary.json").write_text(json.dumps(summary | {"history": history}, indent=1))
    return summary | {"history": history}


def _logger_options(cfg) -> dict:
    """Backend-specific arguments of ``make_logger``."""
    if cfg.logger.backend == "wandb":
        return {"offline": cfg.logger.offline, "project": cfg.logger.project}
    return {}


def _log(logger, values: dict, step: int) -> None:
    """Log scalars at ``step`` (frames), when a logger is configured."""
    if logger is None:
        return
    for key, value in values.items():
        logger.log_scalar(key, float(value), step=step)


def _evaluate(agent, eval_env, cfg, max_steps: int, logger, frames: int) -> dict:
    """Deterministic evaluation episodes, logged as ``eval/return`` (and its std) at ``frames``."""
    eval_env.set_seed(cfg.seed + 10_000 + frames)  # the same episodes in a resumed run
    returns = evaluate(agent.policy, eval_env, episodes=cfg.eval.episodes, max_steps=max_steps)
    returns = torch.tensor(returns)
    result = {"frames": frames, "mean": returns.mean().item(), "std": returns.std(unbiased=False).item()}
    _log(logger, {"eval/return": result["mean"], "eval/return_std": result["std"]}, frames)
    return result


def _checkpoint(ckpt_dir, cfg, agent, optimizer, updater, buffer, collector, counters, history, *, guard):
    """Everything a resumed run needs, written atomically (see ``save_checkpoint``); its folder.

    The parameters are checked first: a non-finite one stops the run, so the
    last finite checkpoint is never rotated out.
    """
    guard.check_parameters(agent.loss)
    state = {
        "loss": agent.loss.state_dict(),  # networks, targets, entropy coefficient
        "collector": collector.state_dict(),
        "optimizer": optimizer.state_dict(),
        "updates": updater.num_updates,
        **counters,
        "rng": rng_state(),
        "history": history,
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    name = f"step_{counters['frames']:010d}"
    return save_checkpoint(ckpt_dir, name, state, buffer, keep=cfg.checkpoint.keep)


@hydra.main(version_base="1.3", config_path="../conf", config_name="train")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the final mean eval return (for sweepers)."""
    summary = train(cfg, HydraConfig.get().runtime.output_dir)
    return summary["final_eval"]["mean"]


if __name__ == "__main__":
    main()
