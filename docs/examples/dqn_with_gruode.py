"""Recurrent DQN with a GRU-ODE memory: TorchRL's ``dqn_with_rnn`` tutorial, rebuilt.

The tutorial's pipeline (embedding, recurrent module, Q-value MLP, epsilon-greedy
exploration, a collector, a replay buffer of whole trajectories, ``DQNLoss`` run
in recurrent mode, a soft target update) with two changes: the recurrent module
is :class:`~torchrl_gruode.modules.GRUODEModule` where the tutorial has
``LSTMModule``, and the observation is CartPole's state vector rather than
pixels (no CNN). Nothing else here knows that the memory is an ODE: the
primer, ``is_init`` resets and ``set_recurrent_mode`` work as with TorchRL's own
modules.

    python docs/examples/dqn_with_gruode.py --frames 20000

Examples:
    >>> stats = main(total_frames=100, frames_per_batch=50, optim_steps=2, seed=0)
    >>> sorted(stats)
    ['frames', 'losses', 'mean_episode_length', 'updates']
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import TensorDictModule as Mod
from tensordict.nn import TensorDictSequential as Seq
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, GymEnv, InitTracker, StepCounter, TransformedEnv
from torchrl.modules import MLP, EGreedyModule, QValueModule, set_recurrent_mode
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_gruode.modules import GRUODEModule

__all__ = ["main", "make_env", "make_policy"]


def make_env(seed: int = 0) -> TransformedEnv:
    """CartPole-v1 with a step counter and the ``is_init`` marker recurrent modules read.

    Examples:
        >>> make_env().reset()["is_init"]
        tensor([True])
    """
    env = TransformedEnv(GymEnv("CartPole-v1"), Compose(StepCounter(), InitTracker()))
    env.set_seed(seed)
    return env


def make_policy(env: TransformedEnv, hidden_size: int = 64, dt: float = 0.02):
    """Embedding, GRU-ODE, Q-value head; returns ``(policy, exploring policy, epsilon module)``.

    The GRU-ODE integrates its state over ``dt`` between observations (CartPole's
    physics step is 0.02 s). Its primer is appended to ``env``.

    Examples:
        >>> env = make_env()
        >>> policy, explore, _ = make_policy(env)
        >>> explore(env.reset())["action"].shape
        torch.Size([2])
    """
    obs_size = env.observation_spec["observation"].shape[-1]
    feature = Mod(nn.Sequential(nn.Linear(obs_size, hidden_size), nn.Tanh()), ["observation"], ["embed"])
    gruode = GRUODEModule(hidden_size, hidden_size, in_key="embed", out_key="embed", dt=dt)
    env.append_transform(gruode.make_tensordict_primer())
    mlp = Mod(MLP(out_features=2, num_cells=[64]), ["embed"], ["action_value"])
    qval = QValueModule(spec=env.action_spec)
    policy = Seq(feature, gruode, mlp, qval)
    greedy = EGreedyModule(
        annealing_num_steps=1_000_000, spec=env.action_spec, eps_init=0.2
    )
    return policy, Seq(policy, greedy), greedy


def main(
    total_frames: int = 20_000,
    frames_per_batch: int = 50,
    optim_steps: int = 10,
    batch_sequences: int = 4,
    seed: int = 0,
) -> dict:
    """Train; returns the frame count, updates, losses and mean episode length seen.

    Args:
        total_frames: environment frames to collect.
        frames_per_batch: frames per collection (one trajectory chunk stored per batch).
        optim_steps: DQN updates after each collection.
        batch_sequences: chunks sampled per update (each ``frames_per_batch`` long).
        seed: torch and env seed.
    """
    torch.manual_seed(seed)
    env = make_env(seed)
    policy, explore, greedy = make_policy(env)
    loss_fn = DQNLoss(policy, action_space=env.action_spec, delay_value=True)
    updater = SoftUpdate(loss_fn, eps=0.95)
    optim = torch.optim.Adam(policy.parameters(), lr=3e-4)
    collector = Collector(env, explore, frames_per_batch=frames_per_batch, total_frames=total_frames)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(20_000), batch_size=batch_sequences)
    losses, lengths, frames, updates = [], [], 0, 0
    for data in collector:
        frames += data.numel()
        rb.extend(data.unsqueeze(0).to_tensordict().cpu())  # one [1, T] trajectory chunk
        for _ in range(optim_steps):
            sample = rb.sample()
            with set_recurrent_mode(True):  # whole chunks: the state runs through them
                loss = loss_fn(sample)["loss"]
            optim.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
            optim.step()
            updater.step()
            losses.append(loss.item())
            updates += 1
        greedy.step(data.numel())
        ends = data["next", "done"].squeeze(-1)
        lengths += data["next", "step_count"][ends].flatten().tolist()  # finished episodes
        collector.update_policy_weights_()
    collector.shutdown()
    return {
        "frames": frames,
        "updates": updates,
        "losses": losses,
        "mean_episode_length": sum(lengths) / max(len(lengths), 1),
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    stats = main(total_frames=args.frames, seed=args.seed)
    print(f"frames={stats['frames']} updates={stats['updates']} "
          f"final loss={stats['losses'][-1]:.4f} "
          f"mean episode length={stats['mean_episode_length']:.1f}")  # fmt: skip
