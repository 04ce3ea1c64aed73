"""docs/examples/dqn_with_gruode.py: TorchRL's recurrent DQN with GRUODEModule, at a tiny budget."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import torch
from torchrl.modules import set_recurrent_mode
from torchrl.modules.utils import get_primers_from_module

from torchrl_gruode.modules import GRUODEModule

PATH = Path(__file__).resolve().parents[2] / "docs" / "examples" / "dqn_with_gruode.py"


def load_example():
    spec = importlib.util.spec_from_file_location("dqn_with_gruode", PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_trains_at_a_tiny_budget():
    stats = load_example().main(total_frames=150, frames_per_batch=50, optim_steps=3, seed=0)
    assert stats["frames"] == 150 and stats["updates"] == 9
    assert all(math.isfinite(v) for v in stats["losses"])
    assert stats["mean_episode_length"] > 0  # CartPole episodes end inside 150 random-ish frames


def test_the_gruode_module_is_the_only_recurrent_piece():
    example = load_example()
    env = example.make_env()
    policy, explore, _ = example.make_policy(env)
    recurrent = [m for m in policy.modules() if hasattr(m, "make_tensordict_primer")]
    assert len(recurrent) == 1 and isinstance(recurrent[0], GRUODEModule)
    primers = get_primers_from_module(policy)
    assert list(primers.primers.keys()) == ["recurrent_state"]
    # collected step by step, replayed in recurrent mode: the same Q-values
    with torch.no_grad():
        traj = env.rollout(30, explore, break_when_any_done=False)
        with set_recurrent_mode(True):
            replay = policy(traj.exclude("action_value", "embed", ("next", "recurrent_state")))
    torch.testing.assert_close(replay["action_value"], traj["action_value"], atol=1e-5, rtol=1e-5)
    assert traj["next", "recurrent_state"].abs().sum() > 0
