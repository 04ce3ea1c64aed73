"""The cluster path: a Hydra sweep through the submitit launcher (its local executor runs the
code path of its Slurm one: pickled job, a separate process per job, per-job logs)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

TINY = [
    "env=Pendulum-V", "frames.total=200", "frames.init_random=100", "frames.per_batch=100",
    "updates_per_frame=0.02", "buffer.num_slices=2", "buffer.slice_len=4", "buffer.size=1000",
    "eval.every_frames=1000", "eval.episodes=1", "checkpoint.every_frames=200", "progress=false",
    "encoder.hidden_size=8", "encoder.context_size=2", "optim.num_cells=[16]",
]  # fmt: skip


def test_a_two_job_sweep_with_the_submitit_launcher_finishes_with_both_runs_logs(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [
        sys.executable, str(ROOT / "recipes" / "train.py"), "-m", "seed=0,1",
        "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5",
        f"hydra.sweep.dir={sweep}", *TINY,
    ]  # fmt: skip
    env = dict(os.environ, OMP_NUM_THREADS="1")
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "Submitit 'local' sweep output dir" in done.stdout + done.stderr
    runs = sorted(p.parent for p in sweep.rglob("summary.json"))
    assert [r.name for r in runs] == ["0_Pendulum-V_gruode-sac_seed0", "1_Pendulum-V_gruode-sac_seed1"]
    for seed, run in enumerate(runs):
        info = json.loads((run / "run_info.json").read_text())
        assert info["config"]["seed"] == seed and info["env_ids"]["train"] == "Pendulum-V"
        assert json.loads((run / "summary.json").read_text())["frames"] == 200
        rows = (run / "logs" / "scalars" / "eval" / "return.csv").read_text().splitlines()
        assert [r.split(",")[0] for r in rows] == ["200"]  # the final evaluation, logged
        assert (run / "train.log").is_file() and (run / "checkpoints" / "latest").is_file()
    # submitit's own per-job logs: two jobs, each with its stdout and stderr, and a result
    jobs = sorted(p for p in (sweep / ".submitit").iterdir() if p.name.isdigit())  # not "%j"
    assert len(jobs) == 2
    for job in jobs:
        assert (job / f"{job.name}_0_log.out").is_file() and (job / f"{job.name}_0_log.err").is_file()
        assert (job / f"{job.name}_0_result.pkl").is_file()
