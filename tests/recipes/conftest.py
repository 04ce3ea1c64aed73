"""Tiny real training runs shared by the plot and latent recipe tests (made once per session)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

ROOT = Path(__file__).resolve().parents[2]

#: A few hundred frames: two evaluations (200, 400 frames) and one checkpoint each.
TINY_RUN = [
    "frames.total=400", "frames.init_random=200", "frames.per_batch=100", "updates_per_frame=0.05",
    "buffer.num_slices=4", "buffer.slice_len=8", "buffer.size=10000", "eval.every_frames=200",
    "eval.episodes=1", "checkpoint.every_frames=400", "progress=false", "encoder.hidden_size=16",
    "encoder.context_size=4", "optim.num_cells=[32,32]", "env=Pendulum-P",
]  # fmt: skip
ENCODERS = ("gruode", "gru")
SEEDS = (0, 1)


def _load_train():
    path = ROOT / "recipes" / "train.py"
    spec = importlib.util.spec_from_file_location("recipe_train_for_tiny_runs", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.train


@pytest.fixture(scope="session")
def tiny_runs(tmp_path_factory) -> dict:
    """2 encoders x 2 seeds on Pendulum-P, laid out like a Hydra multirun folder.

    Returns ``{"root": <folder above the multirun>, "sweep": <the multirun folder>,
    "runs": {(encoder, seed): run folder}, "summaries": {(encoder, seed): summary.json},
    "encoders": ENCODERS, "seeds": SEEDS}``.
    """
    train = _load_train()
    root = tmp_path_factory.mktemp("tiny_runs")
    sweep = root / "multirun" / "20260101-000000"
    runs, summaries = {}, {}
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        for encoder in ENCODERS:
            for seed in SEEDS:
                cfg = compose("train", overrides=[*TINY_RUN, f"encoder={encoder}", f"seed={seed}"])
                run_dir = sweep / f"encoder={encoder},seed={seed}"
                train(cfg, run_dir)
                runs[encoder, seed] = run_dir
                summaries[encoder, seed] = json.loads((run_dir / "summary.json").read_text())
    return {
        "root": root, "sweep": sweep, "runs": runs, "summaries": summaries,
        "encoders": ENCODERS, "seeds": SEEDS,
    }  # fmt: skip
