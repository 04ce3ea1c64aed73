"""Random-action frames per second: ``make_env(...)`` against the raw gymnasium env.

For each task the raw gymnasium env (``gym.make`` of the base id, with gymnasium's
default wrappers) is stepped in a plain Python loop with ``action_space.sample()``;
the TorchRL env from :func:`torchrl_gruode.envs.make_env` runs
``env.rollout(n, break_when_any_done=False)``, which stacks every step into the
returned TensorDict as a collector would, twice: with a plain uniform policy
(``torch.rand``, the counterpart of ``action_space.sample()``: this ratio measures
the env stack) and with TorchRL's default random policy (``env.rand_action``, which
adds the cost of sampling from the action spec). A last line splits the time per
step: the raw env, :class:`~torchrl_gruode.envs.TaskEnv` alone (``env.base_env``,
no transforms) and the whole stack. Raw and TorchRL runs alternate, and
the medians over the repeats are reported, all measured in the same process.

Usage::

    python benchmarks/env_speed.py [--steps 2000] [--repeats 5] [--tasks Pendulum-V HopperBLT-P]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import torch

from torchrl_gruode.envs import make_env

#: Task name -> gymnasium id of its raw base env.
RAW_IDS = {
    "Pendulum-V": "Pendulum-v1",
    "Pendulum-P": "Pendulum-v1",
    "CartPole-V": None,
    "HopperBLT-P": "HopperBulletEnv-v0",
    "HopperBLT-V": "HopperBulletEnv-v0",
    "Hopper-P": "Hopper-v5",
}


def raw_fps(env: gym.Env, steps: int) -> float:
    """Frames/s of a plain gymnasium loop with random actions (resets included)."""
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


class UniformPolicy:
    """Uniform actions in ``[-1, 1]``: what ``action_space.sample()`` does for gymnasium."""

    def __init__(self, action_dim: int) -> None:
        self.action_dim = action_dim

    def __call__(self, td):
        return td.set("action", torch.rand(self.action_dim).mul_(2.0).sub_(1.0))


def torchrl_fps(env, steps: int, policy=None) -> float:
    """Frames/s of ``env.rollout(steps)`` with random actions (resets included)."""
    start = time.perf_counter()
    env.rollout(steps, policy, break_when_any_done=False)
    return steps / (time.perf_counter() - start)


def main() -> None:
    """Print each task's raw and TorchRL-wrapped frames per second (medians of the repeats)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--tasks", nargs="+", default=["Pendulum-V", "HopperBLT-P"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"torch threads: {torch.get_num_threads()}, steps per repeat: {args.steps}")
    for name in args.tasks:
        raw_id = RAW_IDS.get(name)
        if raw_id is None:
            raise SystemExit(f"no raw gymnasium counterpart known for {name!r}")
        if raw_id.endswith("BulletEnv-v0"):
            import pybullet_envs_gymnasium  # noqa: F401  (registers the ids)
        raw = gym.make(raw_id)
        env = make_env(name, seed=0)
        uniform = UniformPolicy(env.action_spec.shape[-1])
        raw_fps(raw, 100)  # warm-up
        torchrl_fps(env, 100, uniform)
        raw_runs, uni_runs, rand_runs, base_runs = [], [], [], []
        for _ in range(args.repeats):
            raw_runs.append(raw_fps(raw, args.steps))
            uni_runs.append(torchrl_fps(env, args.steps, uniform))
            rand_runs.append(torchrl_fps(env, args.steps))
            base_runs.append(torchrl_fps(env.base_env, args.steps, uniform))
        raw_med = statistics.median(raw_runs)
        uni_med, rand_med = statistics.median(uni_runs), statistics.median(rand_runs)
        base_med = statistics.median(base_runs)
        print(
            f"{name}: raw {raw_id} {raw_med:.0f} fps | make_env, uniform policy {uni_med:.0f} "
            f"fps (ratio {uni_med / raw_med:.2f}) | make_env, env.rand_action {rand_med:.0f} "
            f"fps (ratio {rand_med / raw_med:.2f})"
        )
        # where the time goes, per step: gymnasium, then TaskEnv and EnvBase.step, then
        # the TransformedEnv layer with InitTracker, StepCounter and RewardSum
        raw_us, base_us, full_us = (1e6 / x for x in (raw_med, base_med, uni_med))
        print(
            f"  per step: raw {raw_us:.0f} us | TaskEnv alone {base_us:.0f} us "
            f"(+{base_us - raw_us:.0f}) | with the transforms {full_us:.0f} us "
            f"(+{full_us - base_us:.0f})"
        )
        raw.close()
        env.close()


if __name__ == "__main__":
    main()
