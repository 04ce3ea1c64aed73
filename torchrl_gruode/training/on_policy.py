"""The on-policy training loop (``training = "on_policy_rollouts"``, e.g. ``algo=rl2``): collect, GAE, PPO epochs.

``recipes/train.py`` hands a run whose algorithm trains on fresh rollouts to
:func:`train`. One iteration:

1. **collect** ``frames.per_batch`` fresh frames with the acting policy (TorchRL's
   ``Collector``, ``reset_at_each_iter=True``, so every row of the batch starts at a
   trial start; ``num_envs > 1``: TorchRL's ``SerialEnv`` or ``ParallelEnv``); the
   policy samples and writes ``log pi(a | history)``;
2. **advantages**: the loss's ``advantages`` (one critic-encoder pass per row, TorchRL's ``GAE``);
3. **PPO**: the batch cut into whole trials (:func:`split_trials`), ``ppo_epochs``
   passes of ``num_minibatches`` minibatches of trials, each one
   :class:`~torchrl_gruode.training.Updater` step (guarded against non-finite values);
4. **a model's own updates**, where the algorithm has one (on-policy VariBAD's VAE): the
   batch's trials join its trial buffer (``algo.make_trial_buffer``, kept in checkpoints)
   before the epochs, and after them ``algo.model_batches`` of past trials are each one
   :meth:`~torchrl_gruode.training.Updater.step_model` step on ``loss.model_losses``
   (logged under ``train/model/`` and kept in the history's ``"model"`` list; not counted as
   updates);

then the recipe's evaluation, checkpoint and logging steps
(:mod:`torchrl_gruode.training.loop`).

**The trial** (RL2's defining property). The recurrent state is carried from step to
step by the collector (``("next", state)`` becomes the next step's state) and reset
by the encoder wherever ``is_init`` is set, i.e. where the env was reset. A trial is
therefore one episode of the env the collector sees: :class:`TrialEnv` makes that
episode ``episodes_per_trial`` episodes of the task env on **one task** (the
meta task's draw is pinned between them), reporting ``done`` only at the trial's
end, so ``is_init`` (the reset of the state) marks trial starts only, and a new
task is drawn only there. A new episode inside a trial shows to the encoder as the
task env's reset observation, with the previous action and reward of the episode
before (the meta tasks' own episodes already hold several rollouts of one task,
``SemiCircle``: 2 rollouts of 60 steps of one goal, marked by their rollout flag), so
``episodes_per_trial=1`` (the default) is the trial of those tasks. The PPO update
re-runs the encoders over each trial from a zero state, as collection did.

Examples:
    >>> env = make_trial_env("SemiCircle", seed=0, episodes_per_trial=2)
    >>> td = env.rollout(250, break_when_any_done=True)
    >>> td.shape[0], int(td["is_init"].sum())  # one trial of 2 x 120 steps, one state reset
    (240, 1)
"""

from __future__ import annotations

import functools
import json
import warnings
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.collectors.utils import split_trajectories
from torchrl.envs import (
    Compose,
    EnvBase,
    InitTracker,
    ParallelEnv,
    RewardSum,
    SerialEnv,
    StepCounter,
    TransformedEnv,
)

from torchrl_gruode import keys
from torchrl_gruode.agents import Agent, make_agent
from torchrl_gruode.algorithms import get_algorithm
from torchrl_gruode.envs import env_info, make_env
from torchrl_gruode.training import loop
from torchrl_gruode.training.allocator import configure_allocator
from torchrl_gruode.training.builders import Updater, make_optimizer, trim_padding
from torchrl_gruode.training.config import agent_kwargs, env_spec, logger_kwargs
from torchrl_gruode.training.guard import NonFiniteGuard
from torchrl_gruode.training.logger import make_logger
from torchrl_gruode.training.resume import resume_checkpoint, truncate_logs
from torchrl_gruode.training.run_info import write_run_info
from torchrl_gruode.training.signals import Interrupted, StopOnSignal
from torchrl_gruode.training.validate import validate_config

__all__ = ["TrialEnv", "make_trial_env", "ppo_update", "split_trials", "train"]

#: Keys the trial env writes itself (its own transforms), not the inner episode's.
_EPISODE_KEYS = (keys.IS_INIT, "step_count", "episode_reward")


def _meta_task_env(env: EnvBase):
    """The gymnasium meta task under a TorchRL env (``None`` when the env has no task to pin)."""
    gym_env = getattr(getattr(env, "base_env", env), "gym_env", None)
    task_env = getattr(gym_env, "unwrapped", None)
    return task_env if hasattr(task_env, "task_index") and hasattr(task_env, "task_id") else None


class TrialEnv(EnvBase):
    """``episodes_per_trial`` episodes of ``env`` on one task, as one episode (an RL2 trial).

    When an inner episode ends before the last of the trial, the inner env is reset
    with the task pinned (a meta task keeps its goal or wind; a task without a task
    draw simply starts a new episode) and the step returns that reset observation
    with ``done=False``, the step's reward and the previous action and reward. The
    last inner episode's end is the trial's ``done``. Wrap it in ``InitTracker``,
    ``StepCounter`` and ``RewardSum`` (:func:`make_trial_env` does), which then count
    trials; the inner episode's own ``is_init``, ``step_count`` and ``episode_reward``
    are not passed on.

    Args:
        env: a task env of :func:`~torchrl_gruode.envs.make_env` (batch size ``[]``).

    Keyword Args:
        episodes_per_trial: inner episodes per trial (>= 1).

    Examples:
        >>> env = TrialEnv(make_env("Wind", seed=0), episodes_per_trial=3)
        >>> env.reset()["observation"].shape, env.episodes_per_trial
        (torch.Size([2]), 3)
        >>> TrialEnv(make_env("Wind"), episodes_per_trial=0)
        Traceback (most recent call last):
        ...
        ValueError: episodes_per_trial must be an int >= 1, got episodes_per_trial=0
    """

    def __init__(self, env: EnvBase, *, episodes_per_trial: int):
        if not (isinstance(episodes_per_trial, int) and episodes_per_trial >= 1):
            raise ValueError(
                f"episodes_per_trial must be an int >= 1, got episodes_per_trial={episodes_per_trial!r}"
            )
        if tuple(env.batch_size) != ():
            raise ValueError(f"TrialEnv wraps one env (batch size []), got batch_size={list(env.batch_size)}")
        super().__init__(device=env.device, batch_size=env.batch_size)
        self.env = env
        self.episodes_per_trial = episodes_per_trial
        observation_spec = env.observation_spec.clone()
        for key in _EPISODE_KEYS:
            if key in observation_spec.keys():
                del observation_spec[key]
        self.observation_spec = observation_spec
        self.action_spec = env.action_spec.clone()
        self.reward_spec = env.reward_spec.clone()
        self.done_spec = env.full_done_spec.clone()
        self.episode = 0  # the inner episode of the current trial
        self._inner: TensorDictBase | None = None

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        self.episode = 0
        self._inner = self.env.reset()  # a new trial: the task env draws a new task
        return self._inner.exclude(*_EPISODE_KEYS)

    def _reset_same_task(self) -> TensorDictBase:
        task_env = _meta_task_env(self.env)
        if task_env is None:
            return self.env.reset()
        pinned = task_env.task_index
        task_env.task_index = task_env.task_id
        try:
            return self.env.reset()
        finally:
            task_env.task_index = pinned

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._inner.set(keys.ACTION, tensordict.get(keys.ACTION))
        out = self.env.step(self._inner).get("next")
        self._inner = out
        if out.get(keys.DONE).any() and self.episode + 1 < self.episodes_per_trial:
            self.episode += 1
            self._inner = self._reset_same_task()
            carried = {k: out.get(k) for k in (keys.REWARD, keys.PREV_ACTION, keys.PREV_REWARD)}
            out = self._inner.clone(False).update(carried)
        return out.exclude(*_EPISODE_KEYS)

    def _set_seed(self, seed: int | None) -> None:
        self.env.set_seed(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.env.close(raise_if_closed=raise_if_closed)
        super().close(raise_if_closed=raise_if_closed)


def _make_one(name: str, episodes_per_trial: int, options: dict[str, Any]) -> EnvBase:
    env = make_env(name, **options)
    if episodes_per_trial == 1:
        return env
    trial_steps = episodes_per_trial * env_info(name)["max_steps"]
    return TransformedEnv(
        TrialEnv(env, episodes_per_trial=episodes_per_trial),
        Compose(InitTracker(), StepCounter(max_steps=trial_steps), RewardSum()),
    )


def make_trial_env(
    name: str,
    *,
    seed: int,
    episodes_per_trial: int = 1,
    agent: Agent | None = None,
    num_envs: int = 1,
    parallel: bool = False,
    **options,
) -> EnvBase:
    """The env whose episodes are trials: ``make_env(name, **options)`` (in a :class:`TrialEnv`
    when ``episodes_per_trial > 1``), ``num_envs`` of them in a TorchRL ``SerialEnv`` /
    ``ParallelEnv`` (``parallel``), with the agent's primers appended, seeded.

    Examples:
        >>> env = make_trial_env("Pendulum-V", seed=0, episodes_per_trial=2, num_envs=2)
        >>> type(env.base_env).__name__, env.reset()["observation"].shape
        ('SerialEnv', torch.Size([2, 1]))
    """
    if not (isinstance(num_envs, int) and num_envs >= 1):
        raise ValueError(f"num_envs must be an int >= 1, got num_envs={num_envs!r}")
    make_one = functools.partial(_make_one, name, episodes_per_trial, options)
    if num_envs == 1:
        env = make_one()
    else:
        env = (ParallelEnv if parallel else SerialEnv)(num_envs, make_one)
    if not isinstance(env, TransformedEnv):
        env = TransformedEnv(env)
    for primer in agent.primers if agent is not None else ():
        env.append_transform(primer.clone())
    env.set_seed(seed)
    return env


def split_trials(rows: TensorDictBase, keep: list | None = None) -> TensorDictBase:
    """Cut a collected ``[rows, time]`` batch into its trials: ``[trials, longest]``, padded.

    Each trial is one trajectory of the collector (``("collector", "traj_ids")``),
    from its first step; ``("collector", "mask")`` is False on the padding.
    ``keep``: the keys to keep (default: all).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rows = TensorDict({("collector", "traj_ids"): torch.tensor([[0, 0, 0, 1], [2, 2, 3, 3]]),
        ...                    "x": torch.arange(8.0).view(2, 4)}, [2, 4])
        >>> trials = split_trials(rows)
        >>> trials["x"].tolist(), trials["collector", "mask"].sum(-1).tolist()
        ([[0.0, 1.0, 2.0], [3.0, 0.0, 0.0], [4.0, 5.0, 0.0], [6.0, 7.0, 0.0]], [3, 1, 2, 2])
    """
    if keep is not None:
        rows = rows.select(*keep, keys.TRAJ_IDS, strict=False)
    return split_trajectories(rows, trajectory_key=keys.TRAJ_IDS)


def _trial_keys(agent: Agent) -> list:
    """What the PPO update reads of each step: the encoders' inputs, the action, its
    log-probability, the values and advantages, and the loss's own ``trial_keys``."""
    inputs = [k for enc in agent.encoders for k in enc.in_keys]
    extra = [keys.OBSERVATION, keys.IS_INIT, keys.ACTION, agent.algorithm.log_prob_key,
             "advantage", "value_target", "state_value",
             *getattr(agent.loss, "trial_keys", ())]  # fmt: skip
    return list(dict.fromkeys([*inputs, *extra]))


def ppo_update(run: loop.TrainingRun, data: TensorDictBase, stop=None) -> int:
    """Advantages of a collected batch, then ``ppo_epochs x num_minibatches`` updates on its trials.

    Minibatches are random groups of whole trials (fewer when there are fewer trials
    than ``num_minibatches``), or of single real steps where the algorithm's
    ``minibatches_of`` is ``"steps"`` (on-policy VariBAD's option; each a ``[1, steps]`` batch). Every ``cfg.log_every_updates``-th update's metrics are
    logged and kept in the history. Returns the number of updates done (fewer if
    ``stop`` is requested). With ``algo.skip_first_update``, the run's first batch only
    joins the trial buffer (VariBAD's iteration 0): 0 updates.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> env = make_trial_env("Wind", seed=0)
        >>> agent = make_agent(2, 2, action_spec=env.action_spec, algo="rl2", encoder="gru",
        ...                    hidden_size=8, num_cells=(16,))
        >>> for primer in agent.primers:
        ...     _ = env.append_transform(primer.clone())
        >>> data = next(iter(Collector(env, agent.exploration_policy, frames_per_batch=150, total_frames=150)))
        >>> run = loop.TrainingRun(cfg=OmegaConf.create({"log_every_updates": 1}), run_dir=Path("."),
        ...                        agent=agent, guard=NonFiniteGuard())
        >>> run.updater = Updater(agent, make_optimizer(agent, lr=3e-4))
        >>> ppo_update(run, data), run.updater.num_updates  # 2 epochs x 2 trials of 75 steps
        (4, 4)
        >>> len(run.history["losses"]), "clip_fraction" in run.history["losses"][0]
        (4, True)
    """
    agent, algo = run.agent, run.agent.algorithm
    if algo.skip_first_update and run.frames == data.numel():  # counted: the run's first batch
        _store_trials(run, split_trials(data, keep=_trial_keys(agent)))
        return 0
    rows = agent.loss.advantages(data)
    trials = split_trials(rows, keep=_trial_keys(agent))
    _store_trials(run, trials)  # the trials a model trains from later, these ones included
    steps = algo.minibatches_of == "steps"
    units = trials[trials.get(keys.MASK)] if steps else trials  # [real steps] or [trials, time]
    count = units.shape[0]
    done = 0
    for _ in range(algo.ppo_epochs):
        for index in torch.randperm(count).chunk(min(algo.num_minibatches, count)):
            if stop is not None and stop.requested:
                return done
            batch = units[index].unsqueeze(0) if steps else trim_padding(units[index])
            metrics = run.guard.step(run.updater.step, batch)
            done += 1
            if metrics is not None and run.updater.num_updates % run.cfg.log_every_updates == 0:
                loop.log_scalars(run.logger, {f"train/{k}": v for k, v in metrics.items()}, run.frames)
                run.history["losses"].append({k: float(v) for k, v in metrics.items()})
    model_step = functools.partial(run.updater.step_model, losses=agent.loss.model_losses)
    for batch in algo.model_batches(run.buffer):  # a model's own updates (VariBAD's VAE), logged each
        metrics = run.guard.step(model_step, batch)
        if metrics is not None:
            loop.keep_model_metrics(run, metrics)
    return done


def _store_trials(run: loop.TrainingRun, trials: TensorDictBase) -> None:
    """Add ``trials`` (what the model reads of them) to the run's trial buffer, if it has one."""
    if run.buffer is not None:
        run.buffer.extend_trials(trials.select(*run.agent.loss.model_keys, keys.MASK))


def _count(run: loop.TrainingRun, data: TensorDictBase) -> None:
    """Count a collected batch and log the returns of the trials that finished in it."""
    run.frames += data.numel()
    done = data.get(("next", keys.DONE)).squeeze(-1)
    if done.any():
        returns = data.get(("next", "episode_reward"))[done]
        run.last_return = float(returns[-1])
        loop.log_scalars(run.logger, {"train/episode_return": returns.mean()}, run.frames)
    if run.guard is not None:
        run.guard.frames = run.frames


def train(cfg, run_dir: str | Path) -> dict:
    """One on-policy run described by ``cfg`` in ``run_dir`` (``recipes/train.py`` calls it); a summary.

    ``frames.per_batch`` (a multiple of ``algo.num_envs``) frames per iteration;
    ``frames.init_random``, ``updates_per_frame`` and ``buffer.*`` are not used.
    The summary (also ``summary.json``) is the off-policy recipe's.

    Examples:
        >>> import logging, tempfile
        >>> from hydra import compose, initialize_config_dir
        >>> from torchrl_gruode.training import schema  # noqa: F401
        >>> logging.getLogger("torchrl").setLevel(logging.WARNING)
        >>> with initialize_config_dir(config_dir=str(Path("conf").resolve()), version_base="1.3"):
        ...     cfg = compose("train", overrides=[
        ...         "algo=rl2", "env=Wind", "encoder=gru", "frames.total=150", "frames.per_batch=150",
        ...         "encoder.hidden_size=8", "optim.num_cells=[16]", "eval.episodes=1", "progress=false"])
        >>> train(cfg, tempfile.mkdtemp())["updates"]  # 2 epochs x 2 trials (of 75 steps)
        4
    """
    validate_config(cfg)
    configure_allocator(cfg.allocator)
    run = loop.TrainingRun(cfg, Path(run_dir))
    (env_name, env_options), (eval_name, eval_options) = env_spec(cfg), env_spec(cfg, evaluation=True)
    kwargs = agent_kwargs(cfg)
    algo_cls = get_algorithm(kwargs["algo"])
    algo = algo_cls.from_options({k: kwargs[k] for k in algo_cls.option_names() if k in kwargs})
    if cfg.frames.per_batch % algo.num_envs:
        raise ValueError(
            f"frames.per_batch={cfg.frames.per_batch} must be a multiple of algo.num_envs={algo.num_envs}"
        )
    trial_steps = algo.episodes_per_trial * env_info(env_name)["max_steps"]
    if (cfg.frames.per_batch // algo.num_envs) % trial_steps:
        warnings.warn(
            f"frames.per_batch={cfg.frames.per_batch} / algo.num_envs={algo.num_envs} frames per env is "
            f"not a multiple of the trial length {trial_steps} (episodes_per_trial x episode length): "
            "the last trial of every env is cut at the batch end (its advantages bootstrap from "
            "the value there) and the next batch starts new trials",
            stacklevel=2,
        )
    run.buffer = algo.make_trial_buffer(trial_steps)  # None unless a model trains from past trials
    state = resume_checkpoint(cfg, run.ckpt_dir, run.buffer)  # None: a fresh start
    torch.manual_seed(cfg.seed)

    trial = {"episodes_per_trial": algo.episodes_per_trial}
    run.env = env = make_trial_env(env_name, seed=cfg.seed, num_envs=algo.num_envs, parallel=algo.parallel_envs,
                                   **trial, **env_options)  # fmt: skip
    obs_size = env.observation_spec["observation"].shape[-1]
    action_spec = env.full_action_spec_unbatched[keys.ACTION]
    run.agent = agent = make_agent(obs_size, action_spec.shape[-1], action_spec=action_spec, **kwargs)
    for primer in agent.primers:
        env.append_transform(primer.clone())
    run.eval_env = make_trial_env(eval_name, seed=cfg.seed + 10_000, agent=agent, **trial, **eval_options)
    run.max_steps = algo.episodes_per_trial * env_info(eval_name)["max_steps"]
    write_run_info(run.run_dir, cfg, env_ids={"train": env_name, "eval": eval_name}, options=env_options,
                   resumed_at=None if state is None else state["frames"])  # fmt: skip

    run.guard = NonFiniteGuard(skip=cfg.guard.skip_nonfinite)
    run.guard.watch(agent.loss)
    optim = cfg.optim
    run.optimizer = make_optimizer(agent, lr=optim.lr, encoder_lr=optim.encoder_lr,
                                   decoder_lr=optim.decoder_lr)  # fmt: skip
    run.guard.watch_optimizer(run.optimizer)
    run.updater = Updater(agent, run.optimizer, grad_clip=optim.grad_clip, compile=cfg.compile,
                          precision=cfg.precision)  # fmt: skip
    loop.restore(run, state)
    evaluated = bool(run.history["eval"]) and run.last_eval == run.frames
    final_eval_again = run.frames >= cfg.frames.total and not evaluated
    truncate_logs(run.run_dir / "logs", run.frames, redo=("scalars/eval/",) if final_eval_again else ())
    run.logger = make_logger(cfg.logger.backend, run.run_dir, "logs", **logger_kwargs(cfg))

    if run.frames < cfg.frames.total:
        run.collector = Collector(
            env, agent.exploration_policy, frames_per_batch=cfg.frames.per_batch,
            total_frames=cfg.frames.total, reset_at_each_iter=True,
        )  # fmt: skip
        if state is not None:
            run.collector.load_state_dict(state["collector"])
        # seeded after the collector's own reset at its construction (it draws a task): the
        # batch's reset is then the first draw of this seed, as after a checkpoint below
        env.set_seed(cfg.seed + run.frames)
        bar = loop.ProgressBar(run, total=cfg.frames.total, enabled=cfg.progress)
        with StopOnSignal() as stop:
            for data in run.collector:
                _count(run, data)
                ppo_update(run, data, stop)
                if stop.requested:
                    path = loop.checkpoint(run)
                    print(f"stopped at {run.frames} frames, {run.updater.num_updates} updates: "
                          f"checkpoint {path}")  # fmt: skip
                    run.collector.shutdown()
                    raise Interrupted(stop.signum)
                if run.frames - run.last_eval >= cfg.eval.every_frames:
                    loop.evaluate_now(run)
                if run.frames - run.last_ckpt >= cfg.checkpoint.every_frames or run.frames >= cfg.frames.total:
                    loop.checkpoint(run)
                    env.set_seed(cfg.seed + run.frames)  # the next batch resets: a resumed run replays it
                bar.update(run, data.numel())
        run.collector.shutdown()
        bar.close()
    if not run.history["eval"] or run.last_eval != run.frames:
        loop.evaluate_now(run)
    summary = {"frames": run.frames, "updates": run.updater.num_updates,
               "final_eval": run.history["eval"][-1], "history": run.history}  # fmt: skip
    (run.run_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
