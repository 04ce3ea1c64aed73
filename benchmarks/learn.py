"""Learning check: GRU-ODE SAC on Pendulum-V through the real training recipe.

Prints the evaluation-return curve (deterministic policy, mean over episodes)
and the wall-clock time. The code the paper follows reaches about -180 to -200
mean eval return on Pendulum-V within about 30k-50k frames; on a 2-core CPU the
default budget is the ``cpu_classic`` preset (conf/experiment/cpu_classic.yaml:
20k frames, one update per frame, 16 slices x 32 steps, hidden 64, MLPs [128, 128]);
every argument after the options is a Hydra override of conf/train.yaml, e.g. the
paper's sizes: ``experiment=classic``.

    python benchmarks/learn.py                       # the default budget
    python benchmarks/learn.py frames.total=50000
    python benchmarks/learn.py --run-dir runs/learn encoder=gru
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = ["env=Pendulum-V", "encoder=gruode", "algo=sac", "experiment=cpu_classic"]


def load_train():
    """``recipes/train.py``'s ``train`` function (the recipe is a script, not a module)."""
    spec = importlib.util.spec_from_file_location("train_recipe", ROOT / "recipes" / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.train


def main() -> None:
    """Train with the benchmark's defaults and the given overrides; print the evaluations."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", default="runs/learn_pendulum_v")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of conf/train.yaml")
    args = parser.parse_args()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=DEFAULTS + args.overrides)
    start = time.perf_counter()
    summary = load_train()(cfg, args.run_dir)
    minutes = (time.perf_counter() - start) / 60
    print(f"\n{cfg.env.name} {cfg.encoder.name}-{cfg.algo.name}: {summary['frames']} frames, "
          f"{summary['updates']} updates, {minutes:.1f} min wall-clock")  # fmt: skip
    print("frames   eval return (mean +- std)")
    for point in summary["history"]["eval"]:
        print(f"{point['frames']:>6d}   {point['mean']:9.1f} +- {point['std']:.1f}")
    best = max(p["mean"] for p in summary["history"]["eval"])
    print(f"final={summary['final_eval']['mean']:.1f} best={best:.1f} minutes={minutes:.1f}")


if __name__ == "__main__":
    main()
