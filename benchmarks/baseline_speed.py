"""Update time of the model-based baselines next to GRU-ODE's, in one run (the paper's Table 5).

The paper's Table 5 gives the wall-clock cost of a training run on one GPU: VRM 18 h,
SLAC 3 h, GRU-ODE 12 h. Here the cost that grows with the method is the update, so this
times one full ``Updater.step`` of each arm in one process, round-robin within each
repeat (a drift in the machine's load hits all alike), on the same batch:

* every arm is built by the recipe's own path: ``conf/train.yaml`` composed with the
  task and the arm's overrides, then ``make_agent(**agent_kwargs(cfg))``,
  ``make_optimizer(**optimizer_kwargs(cfg))`` and ``Updater(**updater_kwargs(cfg))``
  (training/config.py), so the sizes are the task family's (Pendulum: 32 whole
  episodes, hidden 128, MLPs [128, 128]);
* the batch is sampled once from the recipe's replay buffer
  (``make_replay_buffer(**buffer_kwargs(cfg))``, the task's slices) filled with
  random-action frames of the task, and cloned before each update;
* arms (``--arms``): ``gruode``, ``gru``, ``lstm`` and ``mlp`` (SAC), ``vrm`` and ``slac`` past their
  model pre-training (``algo.pretrain_updates=0``), ``vrm-pretrain`` (an update of VRM's
  first phase, which trains the first-impression model only), and ``gruode-bf16``,
  ``gru-bf16``, ``mlp-bf16`` (``precision=bf16``: what the precision setting saves at the
  task's settings).

The last line printed is ``<arm>_over_gruode=<ratio>`` for every other arm timed (medians;
``vrm_pretrain`` for ``vrm-pretrain``). Run it with nothing else busy (see update_speed.py)::

    python benchmarks/baseline_speed.py [--task Pendulum-V] [--arms gruode,gru,vrm,slac]
        [--repeats 10] [--warmup 3] [--threads 1] [--device cpu] [--tiny]

``--tiny`` (tests): 4 slices of 8 steps, hidden 16, small models.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from torchrl.collectors import Collector
from update_speed import time_unit  # benchmarks/: one update's seconds (a TD3 cycle halved)

from torchrl_gruode.agents import make_agent
from torchrl_gruode.envs import env_info
from torchrl_gruode.training import Updater, make_optimizer, make_replay_buffer, stored_keys
from torchrl_gruode.training.allocator import configure_allocator
from torchrl_gruode.training.builders import make_task_env
from torchrl_gruode.training.config import (
    agent_kwargs,
    buffer_kwargs,
    env_spec,
    optimizer_kwargs,
    updater_kwargs,
)

CONF = Path(__file__).resolve().parents[1] / "conf"
#: Each arm's overrides of the recipe's config.
ARMS = {
    "gruode": ["encoder=gruode"],
    "gru": ["encoder=gru"],
    "lstm": ["encoder=lstm"],
    "mlp": ["encoder=mlp"],
    "vrm": ["algo=vrm", "algo.pretrain_updates=0"],
    "vrm-pretrain": ["algo=vrm"],
    "slac": ["algo=slac", "encoder=gru", "algo.pretrain_updates=0"],
    # the same agents with bf16 matrix products (the precision setting; falls back to fp32,
    # with a warning, where the machine has no bf16 units)
    "gruode-bf16": ["encoder=gruode", "precision=bf16"],
    "gru-bf16": ["encoder=gru", "precision=bf16"],
    "mlp-bf16": ["encoder=mlp", "precision=bf16"],
}
TINY = [
    "buffer.num_slices=4", "buffer.slice_len=8", "encoder.hidden_size=16",
    "encoder.context_size=4", "optim.num_cells=[32,32]",
]  # fmt: skip
TINY_ALGO = {  # the models' sizes (their own keys)
    "vrm": ["algo.latent_size=4", "algo.rnn_size=16", "algo.model_layers=[16]",
            "algo.decoder_layers=[16]"],
    "slac": ["algo.z1_size=4", "algo.z2_size=8", "algo.model_layers=[16]"],
}  # fmt: skip


def arm_config(task: str, arm: str, tiny: bool, device: str = "cpu"):
    """The recipe's config of ``arm`` on ``task`` (its agent on ``device``)."""
    overrides = [f"env={task}", *ARMS[arm], f"device={device}"]
    if tiny:
        overrides += TINY + TINY_ALGO.get(arm.split("-")[0], [])
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("train", overrides=overrides)


def build(cfg, seed: int):
    """The agent's updater, as recipes/train.py builds it, and its buffer's keys."""
    torch.manual_seed(seed)
    name, options = env_spec(cfg)
    env = make_task_env(name, seed=seed, **options)
    obs, act = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
    agent = make_agent(obs, act, action_spec=env.action_spec, **agent_kwargs(cfg))
    env.close()
    updater = Updater(agent, make_optimizer(agent, **optimizer_kwargs(cfg)), **updater_kwargs(cfg))
    return updater, stored_keys(agent)


def sample_batch(cfg, keys: list, *, seed: int, frames: int):
    """One batch of the recipe's replay buffer filled with random-action frames of the task."""
    name, options = env_spec(cfg)
    env = make_task_env(name, seed=seed, **options)
    buffer = make_replay_buffer(**{**buffer_kwargs(cfg), "size": frames})
    collector = Collector(env, None, frames_per_batch=frames, total_frames=frames, compact_obs=True)
    for data in collector:  # policy None: uniform random actions
        buffer.extend(data.select(*keys, strict=False))
    collector.shutdown()
    return buffer.sample()


def parse_arms(text: str) -> list[str]:
    """The comma-separated ``--arms`` value as a list; an unknown arm stops the benchmark."""
    arms = [a for a in text.split(",") if a]
    unknown = sorted(set(arms) - set(ARMS))
    if unknown:
        raise SystemExit(f"unknown arms {unknown}; choose from {sorted(ARMS)}")
    return arms


def main() -> None:
    """Time one update of each arm, round-robin, and print the medians and the ratios to GRU-ODE."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="Pendulum-V")
    parser.add_argument("--arms", default="gruode,gru,vrm,vrm-pretrain,slac")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tiny", action="store_true", help="tiny sizes (tests)")
    parser.add_argument("--device", default="cpu", help="the agents' and the batch's device (cuda: the paper's Table 5 was one GPU)")
    args = parser.parse_args()
    device = torch.device(args.device)
    arms = parse_arms(args.arms)
    if args.threads > 0:
        torch.set_num_threads(args.threads)

    configs = {arm: arm_config(args.task, arm, args.tiny, args.device) for arm in arms}
    configure_allocator(configs[arms[0]].allocator)  # the recipe's (allocator_speed.py: what it saves)
    built = {arm: build(cfg, args.seed) for arm, cfg in configs.items()}
    # one batch for all, from the first arm's buffer settings (the task family's, shared by
    # every arm): the keys every arm stores (VRM and SLAC read no more than the encoders)
    keys = sorted({k for _, ks in built.values() for k in ks}, key=str)
    first = configs[arms[0]]
    frames = 20 * env_info(env_spec(first)[0])["max_steps"]
    batch = sample_batch(first, keys, seed=args.seed, frames=frames).to(device)
    print(
        f"torch={torch.__version__} device={device} threads={torch.get_num_threads()} task={args.task} "
        f"batch {list(batch.shape)} (valid steps {int(batch.get(('collector', 'mask')).sum())}); "
        f"warmup {args.warmup}, repeats {args.repeats}, round-robin"
    )
    times: dict[str, list[float]] = {arm: [] for arm in arms}
    for i in range(args.warmup + args.repeats):
        for arm, (updater, _) in built.items():
            t = time_unit(updater, batch, device)
            if i >= args.warmup:
                times[arm].append(t)
    print("update (ms)        median      min      max")
    med = {}
    for arm, ts in times.items():
        med[arm] = statistics.median(ts) * 1e3
        print(f"  {arm:<14} {med[arm]:10.1f} {min(ts) * 1e3:8.1f} {max(ts) * 1e3:8.1f}")
    if "gruode" in med:
        ratios = [f"{a.replace('-', '_')}_over_gruode={med[a] / med['gruode']:.3f}"
                  for a in arms if a != "gruode"]  # fmt: skip
        print(" ".join(ratios))


if __name__ == "__main__":
    main()
