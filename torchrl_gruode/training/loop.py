"""The named steps of a training run: collect, update, evaluate, checkpoint (and resume, progress).

``recipes/train.py`` builds the pieces (env, agent, buffer, optimiser, update
step, collector), puts them in a :class:`TrainingRun` and calls these steps in
its loop; each step is a small function of the run, so the recipe reads top to
bottom and a test can call one step alone.

Examples:
    >>> run = TrainingRun(cfg=None, run_dir=Path("."))
    >>> run.counters()
    {'frames': 0, 'last_eval': 0, 'last_ckpt': 0}
"""

from __future__ import annotations

import contextlib
import functools
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from tqdm import tqdm

from torchrl_gruode.training.checkpoint import rng_state, save_checkpoint, set_rng_state
from torchrl_gruode.training.config import env_spec
from torchrl_gruode.training.evaluation import evaluate_rollouts, rollout_len_of, rollout_scalars
from torchrl_gruode.training.resume import keep_learning_rates

__all__ = [
    "TrainingRun",
    "ProgressBar",
    "restore",
    "collect",
    "updates_due",
    "update",
    "keep_model_metrics",
    "evaluate_now",
    "checkpoint",
    "log_scalars",
]


@dataclass
class TrainingRun:
    """What the steps share: the config, the built pieces, the counters and the history.

    ``history`` holds the evaluations (``{"frames", "mean", "std"}``) and the logged
    losses; ``frames`` counts collected frames, ``last_eval`` / ``last_ckpt`` the
    frame of the last evaluation / checkpoint.

    Examples:
        >>> run = TrainingRun(cfg=None, run_dir=Path("runs/x"))
        >>> run.ckpt_dir.as_posix(), run.counters(), run.history
        ('runs/x/checkpoints', {'frames': 0, 'last_eval': 0, 'last_ckpt': 0}, {'eval': [], 'losses': []})
    """

    cfg: Any
    run_dir: Path
    agent: Any = None
    env: Any = None
    eval_env: Any = None
    max_steps: int = 0  # the evaluation env's episode length bound
    buffer: Any = None
    keys: list = field(default_factory=list)  # what the buffer keeps of each frame
    optimizer: Any = None
    updater: Any = None
    guard: Any = None
    logger: Any = None
    collector: Any = None
    frames: int = 0
    last_eval: int = 0
    last_ckpt: int = 0
    last_return: float = float("nan")  # the last finished training episode's return
    history: dict = field(default_factory=lambda: {"eval": [], "losses": []})

    @property
    def ckpt_dir(self) -> Path:
        """``<run dir>/checkpoints``."""
        return Path(self.run_dir) / "checkpoints"

    def counters(self) -> dict[str, int]:
        """The counters a checkpoint stores."""
        return {"frames": self.frames, "last_eval": self.last_eval, "last_ckpt": self.last_ckpt}


def log_scalars(logger, values: dict, step: int) -> None:
    """Log scalars at ``step`` (frames), when a logger is configured (``None``: nothing).

    Examples:
        >>> log_scalars(None, {"eval/return": 1.0}, 100)
    """
    if logger is None:
        return
    for key, value in values.items():
        logger.log_scalar(key, float(value), step=step)


def restore(run: TrainingRun, state: dict | None) -> TrainingRun:
    """Load a resumed checkpoint's ``state`` into the run (``None``: a fresh start, nothing to do).

    The networks, targets and entropy coefficient, the optimiser (keeping the
    configured learning rates), the update count, counters, history and random
    states (the collector's state is loaded where the collector is built).

    Examples:
        >>> restore(TrainingRun(cfg=None, run_dir=Path(".")), None).frames
        0
    """
    if state is None:
        return run
    run.agent.loss.load_state_dict(state["loss"])
    for name, (old, new) in keep_learning_rates(run.optimizer, state["optimizer"]).items():
        print(f"learning rate of {name}: {old} (checkpoint) -> {new} (config)")
    run.frames, run.last_eval, run.last_ckpt = state["frames"], state["last_eval"], state["last_ckpt"]
    run.updater.num_updates = state["updates"]
    run.history = state["history"]
    set_rng_state(state["rng"])
    print(f"resumed at {run.frames} frames, {run.updater.num_updates} updates")
    return run


def collect(run: TrainingRun, data: TensorDictBase) -> None:
    """Count a collected batch, store it in the replay buffer and log finished episodes' returns.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_gruode.training import make_replay_buffer
        >>> data = TensorDict({"action": torch.zeros(4, 1), "episode_reward": torch.zeros(4, 1),
        ...                    "next": {"reward": torch.ones(4, 1),
        ...                             "done": torch.tensor([[False], [True], [False], [False]])}},
        ...                   batch_size=[4])
        >>> run = TrainingRun(cfg=None, run_dir=Path("."), keys=["action", ("next", "reward")],
        ...                   buffer=make_replay_buffer(size=10, num_slices=1, slice_len=2))
        >>> collect(run, data)
        >>> run.frames, len(run.buffer), run.last_return
        (4, 4, 1.0)
    """
    run.frames += data.numel()
    run.buffer.extend(data.select(*run.keys, strict=False))
    done = data.get(("next", "done")).squeeze(-1)
    if done.any():
        # compact_obs drops ("next", "episode_reward"): add the last reward back
        episode_returns = (data.get("episode_reward") + data.get(("next", "reward")))[done]
        run.last_return = float(episode_returns[-1])
        log_scalars(run.logger, {"train/episode_return": episode_returns.mean()}, run.frames)
    if run.guard is not None:
        run.guard.frames = run.frames  # a non-finite value is reported at this frame


def updates_due(run: TrainingRun, new_frames: int) -> int:
    """The updates owed for a batch of ``new_frames`` collected frames: ``updates_per_frame``
    each; with ``frames.init_updates``, the first update phase also counts the frames
    collected before it (pomdp-baselines' first iteration after its random pool); with
    ``frames.random_batch_updates=false``, none for the batch that completes the random
    phase (pomdp-baselines' learner with a count of updates per iteration, the meta tasks:
    its first updates follow the first rollouts of the policy).

    Examples:
        >>> from types import SimpleNamespace as NS
        >>> cfg = NS(updates_per_frame=1.0, frames=NS(init_updates=True, init_random=1000))
        >>> run = TrainingRun(cfg=cfg, run_dir=Path("."))
        >>> run.frames, run.updater = 1000, NS(num_updates=0)
        >>> updates_due(run, 200)
        1000
        >>> run.updater.num_updates = 1000
        >>> updates_due(run, 200)
        200
        >>> meta = NS(updates_per_frame=0.5, frames=NS(init_updates=False, init_random=1000,
        ...                                             random_batch_updates=False))
        >>> run = TrainingRun(cfg=meta, run_dir=Path("."))
        >>> run.frames, run.updater = 1000, NS(num_updates=0)
        >>> updates_due(run, 200)  # the last random batch
        0
        >>> run.frames = 1200
        >>> updates_due(run, 200)  # the policy's first batch
        100
    """
    cfg = run.cfg
    if cfg.frames.init_updates and run.updater.num_updates == 0:
        new_frames = run.frames
    elif not getattr(cfg.frames, "random_batch_updates", True) and run.frames - new_frames < cfg.frames.init_random:
        return 0  # the batch holds random frames (the older configs have no such key)
    return round(new_frames * cfg.updates_per_frame)


def update(run: TrainingRun, n_updates: int, stop=None) -> None:
    """``n_updates`` guarded gradient updates on replay-buffer samples (fewer if ``stop`` is requested).

    Every ``cfg.log_every_updates``-th update's metrics are logged and kept in the
    history; an update the guard skips (a non-finite value) logs nothing. Then, when all
    were made, the algorithm's own model steps (``algorithm.model_updates``: off-policy
    VariBAD's ELBO steps with ``vae_updates_per_batch``), each on a fresh sample; the
    last one's metrics are logged under ``train/model/`` and kept in ``history["model"]``.

    The wall-clock seconds spent here add up in ``history["seconds"]`` (checkpoints keep it,
    so a resumed run's total is the whole run's): ``"update"`` for the RL updates and
    ``"model"`` for the model steps, the cost of a method's updates in the run itself, as the
    paper's Table 5 compares them.

    Examples:
        >>> run = TrainingRun(cfg=None, run_dir=Path("."))
        >>> update(run, 0)
        >>> run.history["seconds"]["update"] >= 0, run.history["seconds"]["model"]
        (True, 0.0)
    """
    seconds = run.history.setdefault("seconds", {})
    with _timed(seconds, "update"):
        for _ in range(n_updates):
            if stop is not None and stop.requested:
                return
            metrics = run.guard.step(run.updater.step, run.buffer.sample())  # None: skipped
            if metrics is not None and run.updater.num_updates % run.cfg.log_every_updates == 0:
                log_scalars(run.logger, {f"train/{k}": v for k, v in metrics.items()}, run.frames)
                run.history["losses"].append({k: float(v) for k, v in metrics.items()})
    seconds.setdefault("model", 0.0)
    model_steps = run.agent.algorithm.model_updates(n_updates, loss=run.agent.loss) if n_updates else 0
    if model_steps == 0:  # most losses have no model of their own (no model_losses)
        return
    step = functools.partial(run.updater.step_model, losses=run.agent.loss.model_losses)
    last = None
    with _timed(seconds, "model"):
        for _ in range(model_steps):
            if stop is not None and stop.requested:
                return
            metrics = run.guard.step(step, run.buffer.sample())  # None: skipped
            last = metrics if metrics is not None else last
    if last is not None:
        keep_model_metrics(run, last)


@contextlib.contextmanager
def _timed(seconds: dict, key: str):
    """Add the wall-clock seconds of the block to ``seconds[key]`` (also when it returns early)."""
    start = time.perf_counter()
    try:
        yield
    finally:
        seconds[key] = seconds.get(key, 0.0) + time.perf_counter() - start


def keep_model_metrics(run: TrainingRun, metrics) -> None:
    """Log a model step's metrics (``Updater.step_model``) under ``train/model/`` and keep them
    in ``history["model"]``: the off-policy loop's (:func:`update`) and the on-policy one's.

    Examples:
        >>> run = TrainingRun(cfg=None, run_dir=Path("."))  # no logger: kept only
        >>> keep_model_metrics(run, {"loss_kl": 0.5})
        >>> run.history["model"]
        [{'loss_kl': 0.5}]
    """
    log_scalars(run.logger, {f"train/model/{k}": v for k, v in metrics.items()}, run.frames)
    run.history.setdefault("model", []).append({k: float(v) for k, v in metrics.items()})


def evaluate_now(run: TrainingRun) -> dict:
    """Deterministic evaluation episodes, logged as ``eval/return`` (and its std), kept in the history.

    The eval env is reseeded from the frame count, so a resumed run plays the
    same episodes. Returns ``{"frames", "mean", "std"}``. On a meta-RL task whose
    evaluation episode holds several rollouts (SemiCircle's 2, HalfCheetahDir's 2, an RL2
    trial's rollouts of each of its episodes) it also logs ``eval/return_rollout_1`` ...
    ``eval/return_rollout_K``, the mean over the episodes of the return within rollout k
    (``eval/return`` is their sum), and keeps them in the result as ``"rollout_means"``.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> from torchrl.envs.utils import RandomPolicy
        >>> from torchrl_gruode.envs import make_env
        >>> cfg = OmegaConf.create({"seed": 0, "env": {"name": "SemiCircle"}, "eval": {"episodes": 2}})
        >>> env = make_env("SemiCircle", task_set="eval", task_order="cycle")
        >>> run = TrainingRun(cfg=cfg, run_dir=Path("."), eval_env=env, max_steps=120)
        >>> run.agent = type("Agent", (), {"policy": RandomPolicy(env.action_spec)})()
        >>> result = evaluate_now(run)
        >>> sorted(result), sum(result["rollout_means"]) == result["mean"]
        (['frames', 'mean', 'rollout_means', 'std'], True)
    """
    cfg = run.cfg
    run.eval_env.set_seed(cfg.seed + 10_000 + run.frames)
    rollout_len = rollout_len_of(env_spec(cfg, evaluation=True)[0])
    played = evaluate_rollouts(run.agent.policy, run.eval_env, episodes=cfg.eval.episodes,
                               max_steps=run.max_steps, rollout_len=rollout_len)  # fmt: skip
    returns = torch.tensor(played.returns)
    result = {"frames": run.frames, "mean": returns.mean().item(), "std": returns.std(unbiased=False).item()}
    per_rollout = rollout_scalars(played.rollouts)  # {} with one rollout per episode
    log_scalars(run.logger, {"eval/return": result["mean"], "eval/return_std": result["std"], **per_rollout},
                run.frames)  # fmt: skip
    if per_rollout:
        result["rollout_means"] = list(per_rollout.values())
    run.last_eval = run.frames
    run.history["eval"].append(result)
    return result


def checkpoint(run: TrainingRun) -> Path:
    """Write everything a resumed run needs, atomically (see ``save_checkpoint``); its folder.

    The parameters are checked first: a non-finite one stops the run, so the
    last finite checkpoint is never rotated out.

    Examples:
        >>> import tempfile
        >>> from torchrl.collectors import Collector
        >>> from torchrl_gruode.agents import make_agent
        >>> from torchrl_gruode.envs import make_env
        >>> from torchrl_gruode.training import Updater, make_optimizer, make_replay_buffer
        >>> from torchrl_gruode.training.guard import NonFiniteGuard
        >>> env = make_env("Pendulum-V", seed=0)
        >>> agent = make_agent(1, 1, action_spec=env.action_spec, hidden_size=8)
        >>> optimizer = make_optimizer(agent, lr=3e-4)
        >>> run = TrainingRun(
        ...     cfg=OmegaConf.create({"checkpoint": {"keep": 1}}), run_dir=Path(tempfile.mkdtemp()),
        ...     agent=agent, guard=NonFiniteGuard(), optimizer=optimizer, updater=Updater(agent, optimizer),
        ...     buffer=make_replay_buffer(size=100, num_slices=1, slice_len=2),
        ...     collector=Collector(env, None, frames_per_batch=10, total_frames=10))
        >>> run.frames = 10
        >>> path = checkpoint(run)
        >>> path.name, run.last_ckpt, sorted(p.name for p in path.iterdir())
        ('step_0000000010', 10, ['buffer', 'state.pt'])
    """
    run.guard.check_parameters(run.agent.loss)
    run.last_ckpt = run.frames
    state = {
        "loss": run.agent.loss.state_dict(),  # networks, targets, entropy coefficient
        "collector": run.collector.state_dict(),
        "optimizer": run.optimizer.state_dict(),
        "updates": run.updater.num_updates,
        **run.counters(),
        "rng": rng_state(),
        "history": run.history,
        "config": OmegaConf.to_container(run.cfg, resolve=True),
    }
    name = f"step_{run.frames:010d}"
    return save_checkpoint(run.ckpt_dir, name, state, run.buffer, keep=run.cfg.checkpoint.keep)


class ProgressBar:
    """A tqdm bar over frames with the collection speed, update speed and last returns.

    Examples:
        >>> run = TrainingRun(cfg=None, run_dir=Path("."))
        >>> bar = ProgressBar(run, total=10, enabled=False)
        >>> run.frames = 5
        >>> bar.update(run, 5)
        >>> bar.close()
    """

    def __init__(self, run: TrainingRun, *, total: int, enabled: bool = True):
        self.bar = tqdm(total=int(total), initial=run.frames, disable=not enabled, file=sys.stdout)
        self.start, self.frames = time.perf_counter(), run.frames
        self.updates = run.updater.num_updates if run.updater is not None else 0

    def update(self, run: TrainingRun, n: int) -> None:
        """Advance by ``n`` frames and refresh the speeds and returns."""
        elapsed = time.perf_counter() - self.start
        updates = run.updater.num_updates if run.updater is not None else 0
        self.bar.update(n)
        self.bar.set_postfix(
            fps=f"{(run.frames - self.frames) / elapsed:.0f}",
            ups=f"{(updates - self.updates) / elapsed:.1f}",
            ret=f"{run.last_return:.1f}",
            eval=f"{run.history['eval'][-1]['mean']:.1f}" if run.history["eval"] else "-",
        )

    def close(self) -> None:
        """Close the bar."""
        self.bar.close()
