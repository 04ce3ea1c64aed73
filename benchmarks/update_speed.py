"""Update speed: one full training update per encoder core, plus acting latency and collection rate.

What it measures, all in one run and one process:

* **update time**: one full ``Updater.step`` (the losses -- critic, actor,
  entropy coefficient, context KL --, one backward, the gradient norms, the Adam
  step and the Polyak target update) of the library's real agents at the
  paper's settings: WalkerBLT-P sizes (observation 13, action 6), embeddings
  32/16/16, hidden 128, context 64, MLPs [256, 256], GRU-ODE with Euler 1 step,
  on one fixed batch of 64 slices x 64 steps (the sampler draws 65 so the last
  step has its next step), cloned before each update. ``--data synthetic`` (the
  default) builds that batch with exactly the keys and shapes a sampled batch
  has and every step valid, as in training once episodes are long;
  ``--data collect`` samples it from a replay buffer filled with 3000
  random-action WalkerBLT-P frames (collector with ``compact_obs=True``, as in
  ``recipes/train.py``), where random episodes last ~10-20 steps, so most of
  each slice is padding (masked out; the dense work is the same). Encoders
  ``gruode``, ``gru``, ``lstm`` and ``mlp`` share the heads and the samples; they
  run round-robin within each repeat, so drifts in machine load hit all alike.
  TD3 updates its actor and targets every second update, so one TD3 repeat
  times two consecutive updates and reports half.
* **acting latency**: one ``agent.exploration_policy`` call in sequential mode at
  batch 1 on a Pendulum-V reset tensordict (the GRU-ODE SAC agent at Pendulum-V
  sizes, observation 1, action 1), median microseconds.
* **collection rate**: frames/s of a TorchRL ``Collector`` (``compact_obs=True``,
  1000 frames per batch) on Pendulum-V with that policy, after one warm-up batch.

Precisions (``--precision fp32 bf16``): every encoder is timed in each precision
(``Updater(precision=...)``: bf16 matrix products under ``torch.autocast``, fp32
masters, state and losses), all in the same round-robin. Per precision it also
prints the achieved GFLOP/s of the update (matmul FLOPs of one update counted by
``torch.utils.flop_counter.FlopCounterMode``, over the median time) and the
measured matmul peak of this machine at the heads' size (``[slices * steps, 256]
@ [256, 256]``) in that precision: the fraction of the roofline the update reaches.

Targets (CPU, paper settings, SAC): gruode/mlp <= 1.5 (stretch 1.25),
gruode/gru <= 1.1, acting <= 150 us, collection >= 1000 frames/s. The last line
printed is ``gruode_over_mlp=<ratio>`` (SAC fp32 medians); with both precisions
the last two are ``gruode_bf16_over_fp32=<ratio>`` and
``gruode_bf16_over_mlp_fp32=<ratio>`` (targets <= 0.4 and <= 0.75).

On a 2-core machine, run it with nothing else busy: with torch's default two
intra-op threads, one competing process makes updates several times slower and
the batch-1 acting latency's tail jump to milliseconds (``--threads 1`` is far
less sensitive, at about 1.6x the idle update time).

    python benchmarks/update_speed.py [--device cpu|cuda] [--repeats 30] [--warmup 5]
        [--encoders gruode,gru,lstm,mlp] [--algos sac,td3] [--data synthetic|collect]
        [--threads N] [--target-encoders true|false] [--precision fp32 [bf16]]
        [--quick] [--tiny]

``--tiny`` (tests): 4 slices x 8 steps, hidden 16, context 4, MLPs [32, 32].
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torch.utils.flop_counter import FlopCounterMode
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_gruode.agents import make_agent
from torchrl_gruode.envs import make_env
from torchrl_gruode.training import Updater, make_optimizer, make_replay_buffer, stored_keys
from torchrl_gruode.training.allocator import ALLOCATORS, configure_allocator
from torchrl_gruode.training.builders import resolve_precision

#: The paper's agent sizes (Table 2/3), shared by every encoder core.
PAPER = dict(
    hidden_size=128,
    context_size=64,
    observation_embedding=32,
    action_embedding=16,
    reward_embedding=16,
    num_cells=(256, 256),
    method="euler",
    steps=1,
)
WALKER_SIZES = (13, 6)  # WalkerBLT-P: observation, action
POLICY_DELAY = {"sac": 1, "td3": 2}
NUM_SLICES, SLICE_LEN = 64, 64
FILL_FRAMES = 3000
#: ``--tiny``: the same benchmark at sizes that take seconds (tests)
TINY = dict(PAPER, hidden_size=16, context_size=4, observation_embedding=8,
            action_embedding=4, reward_embedding=4, num_cells=(32, 32))  # fmt: skip
TINY_SLICES, TINY_SLICE_LEN = 4, 8


# ---------------------------------------------------------------- timing
def sync(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA); nothing on the CPU."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn: Callable[[], object], device: torch.device) -> float:
    """Seconds ``fn()`` takes, with the device synchronised on both ends."""
    sync(device)
    start = time.perf_counter()
    fn()
    sync(device)
    return time.perf_counter() - start


def summary(times: list[float], scale: float) -> tuple[float, float, float]:
    """``(median, min, max)`` of ``times`` multiplied by ``scale``."""
    return statistics.median(times) * scale, min(times) * scale, max(times) * scale


# ---------------------------------------------------------------- the batch
def sample_batch(keys: list, *, seed: int, frames: int = FILL_FRAMES) -> TensorDictBase:
    """One ``[64, 65]`` batch sampled from a buffer of random-action WalkerBLT-P frames."""
    env = make_env("WalkerBLT-P", seed=seed)
    collector = Collector(
        env, None, frames_per_batch=1000, total_frames=frames, compact_obs=True
    )  # policy None: uniform random actions
    buffer = make_replay_buffer(size=frames, num_slices=NUM_SLICES, slice_len=SLICE_LEN)
    for data in collector:
        buffer.extend(data.select(*keys, strict=False))
    collector.shutdown()
    return buffer.sample()


def synthetic_batch(
    observation_size: int, action_size: int, *, seed: int,
    num_slices: int = NUM_SLICES, slice_len: int = SLICE_LEN,
) -> TensorDictBase:  # fmt: skip
    """A ``[64, 65]`` batch with the keys and shapes the sampler returns, every step valid.

    One episode per slice, started at the slice's first step (``is_init``), no
    terminal step; previous action and reward are the shifted action and reward.
    """
    gen = torch.Generator().manual_seed(seed)
    B, T = num_slices, slice_len + 1
    action = torch.rand(B, T, action_size, generator=gen) * 2 - 1
    reward = torch.randn(B, T, 1, generator=gen)
    is_init = torch.zeros(B, T, 1, dtype=torch.bool)
    is_init[:, 0] = True
    false = torch.zeros(B, T, 1, dtype=torch.bool)
    return TensorDict(
        {
            "observation": torch.randn(B, T, observation_size, generator=gen),
            "action": action,
            "prev_action": torch.cat([torch.zeros_like(action[:, :1]), action[:, :-1]], 1),
            "prev_reward": torch.cat([torch.zeros_like(reward[:, :1]), reward[:, :-1]], 1),
            "dt": torch.full((B, T, 1), 0.1),
            "is_init": is_init,
            "next": {
                "reward": reward,
                "done": false,
                "terminated": false.clone(),
                "truncated": false.clone(),
            },
            ("collector", "mask"): torch.ones(B, T, dtype=torch.bool),
        },
        batch_size=[B, T],
    )


# ---------------------------------------------------------------- updates
def build_updater(
    algo: str, encoder: str, device: torch.device, seed: int, target_encoders: bool = True,
    precision: str = "fp32", sizes: dict = PAPER,
) -> Updater:  # fmt: skip
    """The ``Updater`` of a WalkerBLT-P-sized ``algo`` agent with ``encoder``, at ``sizes``."""
    torch.manual_seed(seed)
    agent = make_agent(
        *WALKER_SIZES, algo=algo, encoder=encoder, device=device,
        target_encoders=target_encoders, **sizes,
    )  # fmt: skip
    optimizer = make_optimizer(agent, lr=3e-4)
    return Updater(
        agent, optimizer, tau=0.005, policy_delay=POLICY_DELAY[algo], precision=precision
    )


def time_unit(updater: Updater, batch: TensorDictBase, device: torch.device) -> float:
    """Seconds per update over one ``policy_delay`` cycle (SAC: 1 update; TD3: 2, halved)."""
    n = updater.policy_delay
    batches = [batch.clone() for _ in range(n)]  # the losses may write into the batch
    it = iter(batches)
    return timed(lambda: [updater.step(next(it)) for _ in range(n)], device) / n


def count_flops(updater: Updater, batch: TensorDictBase) -> int:
    """Matmul FLOPs of one update (forward and backward; the counter sees every aten
    matmul, the fused scan's per-step products and weight gradients included)."""
    n = updater.policy_delay
    with FlopCounterMode(display=False) as counter:
        for _ in range(n):
            updater.step(batch.clone())
    return counter.get_total_flops() // n


def time_updates(
    algo: str, encoders: list[str], batch, device, *, warmup: int, repeats: int, seed: int,
    target_encoders: bool = True, precisions: tuple[str, ...] = ("fp32",), sizes: dict = PAPER,
) -> tuple[dict[tuple[str, str], list[float]], dict[tuple[str, str], int]]:
    """Per-update seconds and FLOPs of each ``(encoder, precision)``, round-robin over the repeats."""
    updaters = {
        (enc, prec): build_updater(algo, enc, device, seed, target_encoders, prec, sizes)
        for enc in encoders for prec in precisions
    }  # fmt: skip
    flops = {key: count_flops(updater, batch) for key, updater in updaters.items()}
    times: dict[tuple[str, str], list[float]] = {key: [] for key in updaters}
    for i in range(warmup + repeats):
        for key, updater in updaters.items():
            t = time_unit(updater, batch, device)
            if i >= warmup:
                times[key].append(t)
    return times, flops


def matmul_peak(rows: int, width: int, dtype: torch.dtype, device, repeats: int = 20) -> float:
    """GFLOP/s of a ``[rows, width] @ [width, width]`` matmul in ``dtype`` (fastest of ``repeats``)."""
    a = torch.randn(rows, width, device=device, dtype=dtype)
    b = torch.randn(width, width, device=device, dtype=dtype)
    for _ in range(3):
        a @ b
    times = [timed(lambda: a @ b, device) for _ in range(repeats)]
    return 2 * rows * width * width / min(times) / 1e9  # the best run: the peak


def print_updates(
    algo: str, times: dict[tuple[str, str], list[float]], flops: dict[tuple[str, str], int],
    peaks: dict[str, float],
) -> dict[tuple[str, str], float]:
    """Print each (encoder, precision)'s update times, GFLOP/s and share of the peak; the medians."""
    print(f"{algo.upper()} update (ms)        median      min      max   GFLOP  GFLOP/s  of peak")
    medians = {}
    for (enc, prec), ts in times.items():
        med, lo, hi = summary(ts, 1e3)
        medians[enc, prec] = med
        gflop = flops[enc, prec] / 1e9
        rate = gflop / (med / 1e3)
        print(f"  {enc:<10} {prec:<5} {med:10.1f} {lo:8.1f} {hi:8.1f} {gflop:7.3f} {rate:8.1f}"
              f" {rate / peaks[prec]:8.1%}")  # fmt: skip
    return medians


def print_ratios(
    algo: str, medians: dict[tuple[str, str], float], minima: dict[tuple[str, str], float]
) -> None:
    """Ratios of the medians (and of the fastest runs, less sensitive to a busy machine)."""
    pairs = [
        (("gruode", "fp32"), ("mlp", "fp32"), "<= 1.5, stretch 1.25"),
        (("gruode", "fp32"), ("gru", "fp32"), "<= 1.1"),
        (("lstm", "fp32"), ("gru", "fp32"), ""),
        (("gruode", "bf16"), ("gruode", "fp32"), "<= 0.4, stretch 0.25"),
        (("gruode", "bf16"), ("mlp", "bf16"), "<= 1.3"),
        (("gruode", "bf16"), ("mlp", "fp32"), "<= 0.75"),
        (("mlp", "bf16"), ("mlp", "fp32"), ""),
        (("gru", "bf16"), ("gru", "fp32"), ""),
    ]
    for num, den, target in pairs:
        if num in medians and den in medians:
            note = f"  (target {target})" if target and algo == "sac" else ""
            name = f"{num[0]}[{num[1]}]/{den[0]}[{den[1]}]"
            lo = minima[num] / minima[den]
            print(f"  {algo} {name} = {medians[num] / medians[den]:.3f} (min {lo:.3f}){note}")


# ---------------------------------------------------------------- acting
def make_pendulum_agent(device: torch.device, seed: int):
    """The GRU-ODE SAC agent at Pendulum-V sizes and a Pendulum-V env with its primers."""
    env = make_env("Pendulum-V", seed=seed)
    torch.manual_seed(seed)
    agent = make_agent(
        env.observation_spec["observation"].shape[-1],
        env.action_spec.shape[-1],
        algo="sac",
        encoder="gruode",
        action_spec=env.action_spec,
        device=device,
        **PAPER,
    )
    for primer in agent.primers:
        env.append_transform(primer.clone())
    return agent, env


def acting_latency(device: torch.device, seed: int, calls: int = 1000, warmup: int = 100) -> float:
    """Median microseconds of one exploration-policy step at batch 1 (sequential mode)."""
    agent, env = make_pendulum_agent(device, seed)
    policy = agent.exploration_policy
    td = env.reset().to(device)
    times = []
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for i in range(warmup + calls):
            t = timed(lambda: policy(td), device)
            if i >= warmup:
                times.append(t)
    return statistics.median(times) * 1e6


def collection_rate(device: torch.device, seed: int, batches: int = 4, per_batch: int = 1000) -> float:
    """Frames/s of a Collector on Pendulum-V with the GRU-ODE policy, after one warm-up batch."""
    agent, env = make_pendulum_agent(device, seed)
    collector = Collector(
        env, agent.exploration_policy, frames_per_batch=per_batch,
        total_frames=per_batch * (batches + 1), compact_obs=True,
        policy_device=device, env_device="cpu",
    )  # fmt: skip
    frames, start = 0, None
    for data in collector:
        if start is None:  # the first batch is the warm-up
            start = time.perf_counter()
            continue
        frames += data.numel()
    elapsed = time.perf_counter() - start
    collector.shutdown()
    return frames / elapsed


# ---------------------------------------------------------------- main
def parse_args() -> argparse.Namespace:
    """The command line (the module docstring lists the options)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--encoders", default="gruode,gru,lstm,mlp")
    parser.add_argument("--algos", default="sac,td3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--allocator", default="retain", choices=ALLOCATORS,
                        help="glibc's malloc: keep freed memory (the recipe's default) or its defaults")
    parser.add_argument(
        "--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)"
    )
    parser.add_argument(
        "--data", default="synthetic", choices=["synthetic", "collect"],
        help="the fixed batch: synthesised (all steps valid) or sampled from WalkerBLT-P frames",
    )  # fmt: skip
    parser.add_argument(
        "--target-encoders", default="true", choices=["true", "false"],
        help="false: the targets read the online encoders' contexts (an option of the agents; "
        "the paper's code, and the default, keep Polyak copies of the encoders)",
    )  # fmt: skip
    parser.add_argument(
        "--precision", nargs="+", default=["fp32"], choices=["fp32", "bf16"],
        help="the update's precisions, timed in the same round-robin (bf16: autocast)",
    )  # fmt: skip
    parser.add_argument("--quick", action="store_true", help="few repeats: a smoke check")
    parser.add_argument("--tiny", action="store_true", help="tiny sizes (tests)")
    args = parser.parse_args()
    args.precision = list(dict.fromkeys(args.precision))
    if args.quick:
        args.repeats, args.warmup = min(args.repeats, 3), min(args.warmup, 1)
    args.encoders = [e for e in args.encoders.split(",") if e]
    args.algos = [a for a in args.algos.split(",") if a]
    return args


def main() -> None:
    """Time the updates, the acting latency and the collection rate; print the ratios last."""
    args = parse_args()
    configure_allocator(args.allocator)  # as recipes/train.py does
    device = torch.device(args.device)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    sizes = TINY if args.tiny else PAPER
    slices, slice_len = (TINY_SLICES, TINY_SLICE_LEN) if args.tiny else (NUM_SLICES, SLICE_LEN)
    print(
        f"device={device} torch={torch.__version__} threads={torch.get_num_threads()} "
        f"batch=[{slices} slices, {slice_len}+1 steps] WalkerBLT-P sizes {WALKER_SIZES} "
        f"hidden {sizes['hidden_size']} context {sizes['context_size']} "
        f"MLP {list(sizes['num_cells'])} "
        f"euler x{sizes['steps']}; target encoders {args.target_encoders}; "
        f"precisions {' '.join(args.precision)}; warmup {args.warmup}, repeats {args.repeats}"
    )
    for prec in args.precision:
        if resolve_precision(prec, device) != prec:
            raise SystemExit(f"precision {prec} is not available on {device}: nothing to compare")
    if args.data == "collect":
        probe = make_agent(*WALKER_SIZES, encoder=args.encoders[0], **sizes)
        batch = sample_batch(stored_keys(probe), seed=args.seed)
    else:
        batch = synthetic_batch(
            *WALKER_SIZES, seed=args.seed, num_slices=slices, slice_len=slice_len
        )
    batch = batch.to(device)
    valid = int(batch.get(("collector", "mask")).sum())
    print(f"batch ({args.data}): {list(batch.shape)}, valid steps {valid} of {batch.numel()}")
    rows, width = batch.numel(), sizes["num_cells"][0]
    dtypes = {"fp32": torch.float32, "bf16": torch.bfloat16}
    peaks = {prec: matmul_peak(rows, width, dtypes[prec], device) for prec in args.precision}
    for prec, peak in peaks.items():
        print(f"matmul peak {prec} ([{rows}, {width}] @ [{width}, {width}]): {peak:.4g} GFLOP/s")

    sac_medians = {}
    for algo in args.algos:
        times, flops = time_updates(
            algo, args.encoders, batch, device,
            warmup=args.warmup, repeats=args.repeats, seed=args.seed,
            target_encoders=args.target_encoders == "true",
            precisions=tuple(args.precision), sizes=sizes,
        )  # fmt: skip
        medians = print_updates(algo, times, flops, peaks)
        minima = {key: min(ts) for key, ts in times.items()}
        print_ratios(algo, medians, minima)
        if algo == "sac":
            sac_medians = medians

    # --quick (a smoke check): a tenth of the calls and frames
    latency = acting_latency(device, args.seed, calls=100 if args.quick else 1000, warmup=20 if args.quick else 100)
    where = "gruode SAC, Pendulum-V, batch 1, sequential"
    print(f"acting latency ({where}): {latency:.1f} us (target <= 150)")
    fps = collection_rate(device, args.seed, batches=1 if args.quick else 4, per_batch=250 if args.quick else 1000)
    print(f"collection (gruode SAC, Pendulum-V, compact_obs): {fps:.0f} frames/s (target >= 1000)")
    med = sac_medians
    if ("gruode", "fp32") in med and ("mlp", "fp32") in med:
        print(f"gruode_over_mlp={med['gruode', 'fp32'] / med['mlp', 'fp32']:.3f}")
    if ("gruode", "bf16") in med and ("gruode", "fp32") in med:
        print(f"gruode_bf16_over_fp32={med['gruode', 'bf16'] / med['gruode', 'fp32']:.3f}")
        if ("mlp", "fp32") in med:
            print(f"gruode_bf16_over_mlp_fp32={med['gruode', 'bf16'] / med['mlp', 'fp32']:.3f}")


if __name__ == "__main__":
    main()
