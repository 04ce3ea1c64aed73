"""What ``allocator=retain`` saves: one update's time and page faults, glibc's defaults against it.

glibc's allocator state belongs to the process, and its default (a dynamic mmap threshold)
cannot be restored once ``mallopt`` has set it, so each (arm, allocator) is timed in a
fresh child process; the children alternate (system, retain, system, ...) over ``--rounds``,
so a drift in the machine's load hits both alike. Each child builds the arm as the recipe
does (benchmarks/baseline_speed.py: the task family's settings, the recipe's buffer and
batch), sets the allocator before building anything, and times ``--updates`` updates after
``--warmup``, with the minor page faults (``getrusage``) of each and the peak RSS.

Printed per arm and allocator: the median update time over all its updates, the median
page faults per update and the largest peak RSS; the last line is
``<arm>_retain_over_system=<ratio>`` per arm (medians). Run it with nothing else busy::

    python benchmarks/allocator_speed.py [--task Pendulum-V] [--arms gruode,gru,mlp]
        [--rounds 3] [--updates 5] [--warmup 2] [--threads 1] [--tiny]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys

#: The library's allocators (training/allocator.py), in the order each round runs them: the default first.
ORDER = ("system", "retain")


def child(arm: str, allocator: str, args) -> dict:
    """Time ``args.updates`` updates of ``arm`` in this process, under ``allocator``."""
    from torchrl_gruode.training.allocator import configure_allocator

    tuned = configure_allocator(allocator)  # first: before any tensor is allocated
    import torch
    from baseline_speed import arm_config, build, sample_batch
    from update_speed import time_unit

    from torchrl_gruode.envs import env_info
    from torchrl_gruode.training.config import env_spec

    if args.threads > 0:
        torch.set_num_threads(args.threads)
    cfg = arm_config(args.task, arm, args.tiny)
    updater, keys = build(cfg, 0)
    frames = 20 * env_info(env_spec(cfg)[0])["max_steps"]
    batch = sample_batch(cfg, keys, seed=0, frames=frames)
    cpu = torch.device("cpu")
    for _ in range(args.warmup):
        time_unit(updater, batch, cpu)
    ms, faults = [], []
    for _ in range(args.updates):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        ms.append(time_unit(updater, batch, cpu) * 1e3)
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    return {"ms": ms, "faults": faults, "rss_mib": rss, "tuned": tuned}


def main() -> None:
    """Time each arm's updates under each allocator setting, in child processes, and print them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="Pendulum-V")
    parser.add_argument("--arms", default="gruode,gru,mlp")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--updates", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    parser.add_argument("--tiny", action="store_true", help="tiny sizes (tests)")
    parser.add_argument("--child", nargs=2, metavar=("ARM", "ALLOCATOR"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(*args.child, args)))
        return
    from baseline_speed import parse_arms  # benchmarks/ (this script's folder is on sys.path)

    arms = parse_arms(args.arms)
    common = ["--task", args.task, "--updates", str(args.updates), "--warmup", str(args.warmup),
              "--threads", str(args.threads)] + (["--tiny"] if args.tiny else [])  # fmt: skip
    results = {(arm, a): [] for arm in arms for a in ORDER}
    for _ in range(args.rounds):
        for allocator in ORDER:
            for arm in arms:
                out = subprocess.run([sys.executable, __file__, "--child", arm, allocator, *common],
                                     capture_output=True, text=True, check=True)  # fmt: skip
                results[arm, allocator].append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(f"task={args.task} threads={args.threads} rounds={args.rounds} updates={args.updates} "
          f"(each (arm, allocator) in its own process, alternating)")  # fmt: skip
    print("update (ms)               median   faults/update   peak RSS (MiB)")
    med = {}
    for (arm, allocator), runs in results.items():
        med[arm, allocator] = statistics.median(t for r in runs for t in r["ms"])
        faults = statistics.median(f for r in runs for f in r["faults"])
        rss = max(r["rss_mib"] for r in runs)
        note = "" if allocator == "system" or runs[0]["tuned"] else "  (not glibc: unchanged)"
        print(
            f"  {arm:<8} {allocator:<8} {med[arm, allocator]:10.1f} {faults:15.0f} {rss:16.0f}{note}"
        )
    print(
        " ".join(
            f"{arm}_retain_over_system={med[arm, 'retain'] / med[arm, 'system']:.3f}"
            for arm in arms
        )
    )


if __name__ == "__main__":
    main()
