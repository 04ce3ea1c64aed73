"""Train a context-encoder agent (GRU-ODE by default) with SAC or TD3.

    python recipes/train.py env=WalkerBLT-P experiment=pybullet
    python recipes/train.py -m seed=0,1,2 encoder=gruode,gru env=Pendulum-V
    python recipes/train.py resume=true hydra.run.dir=<an earlier run folder>   # or resume=auto

Reads top to bottom: config checks, buffer and resumed checkpoint, env, agent
(encoders, heads, loss), optimiser and update step, collector, then the loop of
named steps (torchrl_gruode/training/loop.py): collect, update, evaluate,
checkpoint. Non-finite values stop the run (training/guard.py); SIGINT/SIGTERM
stop it after the current update with a checkpoint (training/signals.py). An
algorithm that trains on fresh rollouts (``training="on_policy_rollouts"``, e.g.
``algo=rl2``) runs the on-policy loop of torchrl_gruode/training/on_policy.py instead.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from torchrl.collectors import Collector

from torchrl_gruode.agents import make_agent
from torchrl_gruode.algorithms import get_algorithm
from torchrl_gruode.envs import env_info
from torchrl_gruode.training import (
    Updater,
    loop,
    make_logger,
    make_optimizer,
    make_task_env,
    on_policy,
)
from torchrl_gruode.training.allocator import configure_allocator
from torchrl_gruode.training.builders import make_replay_buffer, stored_keys
from torchrl_gruode.training.config import (
    agent_kwargs,
    buffer_kwargs,
    env_spec,
    logger_kwargs,
    optimizer_kwargs,
    updater_kwargs,
)
from torchrl_gruode.training.guard import NonFiniteGuard
from torchrl_gruode.training.resume import resume_checkpoint, truncate_logs
from torchrl_gruode.training.run_info import write_run_info
from torchrl_gruode.training.signals import Interrupted, StopOnSignal
from torchrl_gruode.training.validate import validate_config


def train(cfg: DictConfig, run_dir: str | Path) -> dict:
    """Run one training run described by ``cfg`` in ``run_dir``; returns a summary.

    The summary (also written to ``summary.json``) holds the frame and update
    counts, the final evaluation, the wall-clock seconds of the RL updates (``update_seconds``,
    over all sessions of a resumed run; ``ms_per_update`` per update) and of the model steps
    (``model_seconds``: SLAC's and VRM's pre-training block, BOReL's ELBO steps) and the history
    of evaluations and logged losses.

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
    if get_algorithm(cfg.algo.name).training == "on_policy_rollouts":  # fresh rollouts, PPO epochs
        return on_policy.train(cfg, run_dir)
    validate_config(cfg)  # ranges, before anything is built (keys and types: at composition)
    configure_allocator(cfg.allocator)  # freed memory kept for reuse (training/allocator.py)
    run = loop.TrainingRun(cfg, Path(run_dir))
    (env_name, env_options), (eval_name, eval_options) = env_spec(cfg), env_spec(cfg, evaluation=True)
    run.buffer = make_replay_buffer(**buffer_kwargs(cfg))
    # --- resume: the checkpoint is read and its config compared before any env is built
    state = resume_checkpoint(cfg, run.ckpt_dir, run.buffer)  # None: a fresh start
    torch.manual_seed(cfg.seed)

    # --- env and agent (bad names and values fail here, before any training)
    run.env = env = make_task_env(env_name, seed=cfg.seed, **env_options)
    obs_size, act_size = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
    run.agent = agent = make_agent(obs_size, act_size, action_spec=env.action_spec, **agent_kwargs(cfg))
    for primer in agent.primers:
        env.append_transform(primer.clone())
    agent.algorithm.bind_replay_buffer(agent.loss, run.buffer, env)  # e.g. PEARL's task contexts
    run.eval_env = make_task_env(eval_name, seed=cfg.seed + 10_000, agent=agent, **eval_options)
    run.max_steps, run.keys = env_info(eval_name)["max_steps"], stored_keys(agent)
    write_run_info(run.run_dir, cfg, env_ids={"train": env_name, "eval": eval_name}, options=env_options,
                   resumed_at=None if state is None else state["frames"])  # fmt: skip

    # --- optimiser, update step (guarded against non-finite values), logger
    run.guard = NonFiniteGuard(skip=cfg.guard.skip_nonfinite)
    run.guard.watch(agent.loss)
    run.optimizer = make_optimizer(agent, **optimizer_kwargs(cfg))
    run.guard.watch_optimizer(run.optimizer)
    run.updater = Updater(agent, run.optimizer, **updater_kwargs(cfg))
    loop.restore(run, state)
    evaluated = bool(run.history["eval"]) and run.last_eval == run.frames
    final_eval_again = run.frames >= cfg.frames.total and not evaluated
    # rows logged after the checkpoint are logged again: cut them (no duplicates)
    truncate_logs(run.run_dir / "logs", run.frames, redo=("scalars/eval/",) if final_eval_again else ())
    run.logger = make_logger(cfg.logger.backend, run.run_dir, "logs", **logger_kwargs(cfg))
    env.set_seed(cfg.seed + run.frames)

    # --- collector (random actions first, then the policy), and the loop
    if run.frames < cfg.frames.total:
        run.collector = Collector(
            env, agent.exploration_policy, frames_per_batch=cfg.frames.per_batch,
            total_frames=cfg.frames.total, init_random_frames=cfg.frames.init_random, compact_obs=True,
        )  # fmt: skip
        if state is not None:  # its frame count and trajectory ids (new ones for new episodes)
            run.collector.load_state_dict(state["collector"])
        bar = loop.ProgressBar(run, total=cfg.frames.total, enabled=cfg.progress)
        with StopOnSignal() as stop:
            for data in run.collector:
                loop.collect(run, data)
                if run.frames >= cfg.frames.init_random:
                    loop.update(run, loop.updates_due(run, data.numel()), stop)
                if stop.requested:  # SIGINT/SIGTERM: checkpoint what was done, then exit 130/143
                    path = loop.checkpoint(run)
                    print(f"stopped at {run.frames} frames, {run.updater.num_updates} updates: "
                          f"checkpoint {path}")  # fmt: skip
                    run.collector.shutdown()
                    raise Interrupted(stop.signum)
                if run.frames - run.last_eval >= cfg.eval.every_frames:
                    loop.evaluate_now(run)
                done = run.frames >= cfg.frames.total
                if run.frames - run.last_ckpt >= cfg.checkpoint.every_frames or done:
                    loop.checkpoint(run)
                    if not done:  # a fresh, seeded episode: a resumed run (which cannot
                        # restore the env's runtime state) then replays this one exactly
                        env.set_seed(cfg.seed + run.frames)
                        run.collector.reset()
                bar.update(run, data.numel())
        run.collector.shutdown()
        bar.close()
    if not run.history["eval"] or run.last_eval != run.frames:
        loop.evaluate_now(run)
    seconds = run.history.get("seconds", {})
    summary = {"frames": run.frames, "updates": run.updater.num_updates,
               "final_eval": run.history["eval"][-1],
               # the wall clock of the RL updates and of the model steps (Table 5's cost)
               "update_seconds": seconds.get("update", 0.0), "model_seconds": seconds.get("model", 0.0),
               "ms_per_update": 1e3 * seconds.get("update", 0.0) / max(run.updater.num_updates, 1),
               "history": run.history}  # fmt: skip
    (run.run_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


@hydra.main(version_base="1.3", config_path="../conf", config_name="train")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the final mean eval return (for sweepers)."""
    summary = train(cfg, HydraConfig.get().runtime.output_dir)
    return summary["final_eval"]["mean"]


if __name__ == "__main__":
    main()
