"""docs/results/park.sh: the unfinished runs of reproduce.sh survive a fresh machine through git.

A scratch repository holds the script; fake run folders stand in for trainings (the resume
itself is train.py's, tested in tests/training)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GIT_ENV = {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t"}  # fmt: skip

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def sh(*args: str, cwd: Path) -> str:
    out = subprocess.run(
        args, cwd=cwd, capture_output=True, text=True, env={**os.environ, **GIT_ENV}
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def fake_run(root: Path, rel: str, commit: str, step: int, finished: bool = False) -> Path:
    run = root / rel
    name = f"step_{step:010d}"
    (run / "checkpoints" / name / "buffer").mkdir(parents=True)
    (run / "checkpoints" / name / "state.pt").write_bytes(os.urandom(64) + bytes([step % 251]))
    (run / "checkpoints" / name / "buffer" / "buffer.pt").write_bytes(os.urandom(32))
    (run / "checkpoints" / "latest").write_text(name)
    (run / ".hydra").mkdir()
    (run / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (run / "logs" / "scalars" / "eval").mkdir(parents=True)
    (run / "logs" / "scalars" / "eval" / "return.csv").write_text(f"{step},-1.0\n")
    (run / "run_info.json").write_text(json.dumps({"git": {"commit": commit, "dirty": False}}))
    if finished:
        (run / "summary.json").write_text("{}")
    return run


@pytest.fixture
def repo(tmp_path: Path) -> tuple[Path, str]:
    main = tmp_path / "main"
    (main / "docs" / "results").mkdir(parents=True)
    for name in ("park.sh", "common.sh"):
        shutil.copy(ROOT / "docs" / "results" / name, main / "docs" / "results" / name)
    (main / ".gitignore").write_text("/runs/\n")
    sh("git", "init", "-q", "-b", "main", cwd=main)
    sh("git", "add", ".", cwd=main)
    sh("git", "commit", "-q", "-m", "start", cwd=main)
    return main, sh("git", "rev-parse", "HEAD", cwd=main).strip()


def park(main: Path, *args: str) -> str:
    return sh("bash", "docs/results/park.sh", *args, cwd=main)


def test_park_commits_the_unfinished_runs_and_unpark_restores_them_on_a_fresh_worktree(
    repo, tmp_path
):
    main, commit = repo
    wt = tmp_path / "frozen"
    sh("git", "worktree", "add", "-q", "--detach", str(wt), commit, cwd=main)
    running = fake_run(wt, "runs/repro/peer/Pendulum-V/gruode-sac/seed0", commit, 7000)
    fake_run(wt, "runs/repro/peer/Pendulum-V/gruode-sac/seed1", commit, 15000, finished=True)
    (running / "checkpoints" / "step_0000006000").mkdir()  # an older one, not the latest
    out = park(main, "park")
    assert "at 7000 frames" in out
    parked = main / "parked" / commit / "runs/repro/peer/Pendulum-V/gruode-sac"
    assert sorted(p.name for p in parked.iterdir()) == ["seed0"]
    assert sorted(p.name for p in (parked / "seed0" / "checkpoints").iterdir()) == [
        "latest",
        "step_0000007000",
    ]
    assert sh("git", "status", "--porcelain", cwd=main) == ""  # committed
    assert "park: 1 unfinished runs" in sh("git", "log", "-1", "--format=%s", cwd=main)
    assert park(main, "list").split() == [
        commit,
        "runs/repro/peer/Pendulum-V/gruode-sac/seed0",
        "7000",
    ]

    # a fresh machine: the worktree and its runs are gone; unpark brings them back
    shutil.rmtree(wt)
    sh("git", "worktree", "prune", cwd=main)
    out = park(main, "unpark", str(tmp_path / "next"))
    new = tmp_path / "next" / f"wt-{commit[:7]}"
    assert sh("git", "rev-parse", "HEAD", cwd=new).strip() == commit
    restored = new / "runs/repro/peer/Pendulum-V/gruode-sac/seed0"
    for rel in ["checkpoints/latest", "checkpoints/step_0000007000/state.pt",
                "checkpoints/step_0000007000/buffer/buffer.pt", "run_info.json",
                ".hydra/config.yaml", "logs/scalars/eval/return.csv"]:  # fmt: skip
        assert (restored / rel).read_bytes() == (parked / "seed0" / rel).read_bytes(), rel
    assert not (new / "runs/repro/peer/Pendulum-V/gruode-sac/seed1").exists()

    # a checkpoint there that is further on is kept; an older one is replaced
    shutil.rmtree(restored)
    fake_run(new, "runs/repro/peer/Pendulum-V/gruode-sac/seed0", commit, 9000)
    assert "kept" in park(main, "unpark", str(tmp_path / "next"))
    assert (restored / "checkpoints" / "latest").read_text() == "step_0000009000"
    shutil.rmtree(restored)
    fake_run(new, "runs/repro/peer/Pendulum-V/gruode-sac/seed0", commit, 3000)
    assert "unparked" in park(main, "unpark", str(tmp_path / "next"))
    assert (restored / "checkpoints" / "latest").read_text() == "step_0000007000"

    # once the run has finished, the next park drops it from parked/ (its results are committed elsewhere)
    (restored / "summary.json").write_text("{}")
    park(main, "park", str(new))
    assert not (main / "parked" / commit).exists()
    assert park(main, "list").strip() == ""
    assert sh("git", "status", "--porcelain", cwd=main) == ""


def test_park_keys_each_run_by_the_commit_it_records_and_reads_every_worktree_by_default(
    repo, tmp_path
):
    main, commit = repo
    other = "0" * 40  # a run started from another commit of the same checkout
    fake_run(main, "runs/repro/comparison/Pendulum-V/gruode/seed0", commit, 2000)
    fake_run(main, "runs/repro/comparison/Pendulum-V/gru/seed0", other, 4000)
    park(main, "park")
    assert (main / "parked" / commit / "runs/repro/comparison/Pendulum-V/gruode/seed0").is_dir()
    assert (main / "parked" / other / "runs/repro/comparison/Pendulum-V/gru/seed0").is_dir()
    assert "Parked runs" in (main / "parked" / "README.md").read_text()


def test_park_refuses_an_unknown_verb(repo):
    main, _ = repo
    out = subprocess.run(
        ["bash", "docs/results/park.sh", "parc"], cwd=main, capture_output=True, text=True
    )
    assert out.returncode == 2 and "usage" in out.stderr


def test_unpark_uses_a_worktree_already_at_the_commit_and_names_its_dead_locks(repo, tmp_path):
    """On the machine that parked, the runs go back into the worktree they ran in (no second
    copy in a new one), and a lock folder no live instance holds is named, since a worktree
    at an older commit runs a reproduce.sh that skips every lock."""
    main, commit = repo
    wt = tmp_path / "arms-wt"
    sh("git", "worktree", "add", "-q", "--detach", str(wt), commit, cwd=main)
    run = fake_run(wt, "runs/repro/peer/Pendulum-V/gruode-sac/seed0", commit, 7000)
    park(main, "park")
    shutil.rmtree(run)  # e.g. removed by hand; the worktree itself is still there
    locks = wt / "runs" / "repro" / "locks"
    (locks / "runs_repro_peer_Pendulum-V_gruode-sac_seed0").mkdir(parents=True)  # no PID
    (locks / "runs_repro_peer_Pendulum-V_gruode-sac_seed1").mkdir()
    (locks / "runs_repro_peer_Pendulum-V_gruode-sac_seed1" / "pid").write_text(f"{os.getpid()}\n")
    out = subprocess.run(["bash", "docs/results/park.sh", "unpark", str(tmp_path / "next")],
                         cwd=main, capture_output=True, text=True, env={**os.environ, **GIT_ENV})  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert f"worktree {wt} at {commit} (already there)" in out.stdout
    assert not (tmp_path / "next").exists()
    assert (run / "checkpoints" / "latest").read_text() == "step_0000007000"
    # neither lock has a live reproduce.sh: one holds no PID, the other pytest's own
    assert "gruode-sac_seed0 has no live instance (PID none)" in out.stderr
    assert f"gruode-sac_seed1 has no live instance (PID {os.getpid()})" in out.stderr


def test_keep_commits_the_final_weights_of_finished_runs_the_figures_need(repo, tmp_path):
    """The latent figure probes trained agents: `keep` (and so every park) commits the weights
    of a finished Pendulum-P comparison run beside its committed results, so that a fresh
    clone can remake the figure; optimiser state and buffer stay behind."""
    import sys

    import torch

    main, commit = repo
    wt = tmp_path / "frozen"
    sh("git", "worktree", "add", "-q", "--detach", str(wt), commit, cwd=main)
    done = fake_run(wt, "runs/repro/comparison/Pendulum-P/gruode/seed0", commit, 15000, finished=True)
    latest = done / "checkpoints" / "step_0000015000" / "state.pt"
    torch.save({"loss": {"w": torch.arange(3.0)}, "frames": 15000, "config": {"seed": 0},
                "optimizer": {"m": torch.zeros(10)}}, latest)  # fmt: skip
    pending = fake_run(wt, "runs/repro/comparison/Pendulum-P/gru/seed0", commit, 15000, finished=True)
    torch.save({"loss": {}, "frames": 15000, "config": {}}, pending / "checkpoints" / "step_0000015000" / "state.pt")
    fake_run(wt, "runs/repro/comparison/Pendulum-V/gruode/seed0", commit, 15000, finished=True)
    for rel in ("Pendulum-P/gruode/seed0", "Pendulum-V/gruode/seed0"):  # what reproduce.sh committed
        results = main / "docs/results/comparison/runs" / rel
        results.mkdir(parents=True)
        (results / "summary.json").write_text("{}")
    env = {**os.environ, **GIT_ENV, "PYTHON": sys.executable}
    out = subprocess.run(["bash", "docs/results/park.sh", "keep"], cwd=main, capture_output=True,
                         text=True, env=env)  # fmt: skip
    assert out.returncode == 0, out.stderr
    kept = main / "docs/results/comparison/runs/Pendulum-P/gruode/seed0/checkpoint/state.pt"
    state = torch.load(kept, weights_only=True)
    assert sorted(state) == ["config", "frames", "loss"] and torch.equal(state["loss"]["w"], torch.arange(3.0))
    assert out.stdout.count("kept the weights of") == 1  # gru: results not committed; Pendulum-V: not kept
    assert not (main / "docs/results/comparison/runs/Pendulum-V/gruode/seed0/checkpoint").exists()
    tracked = sh("git", "ls-files", "docs/results/comparison", cwd=main).split()
    assert tracked == ["docs/results/comparison/runs/Pendulum-P/gruode/seed0/checkpoint/state.pt"]
    again = subprocess.run(["bash", "docs/results/park.sh", "keep"], cwd=main, capture_output=True,
                           text=True, env=env)  # fmt: skip
    assert again.returncode == 0 and "kept" not in again.stdout
    # an export whose commit did not happen (git busy) is made and committed at the next keep
    sh("git", "rm", "-q", "--cached", str(kept.relative_to(main)), cwd=main)
    sh("git", "commit", "-q", "-m", "untrack", cwd=main)
    third = subprocess.run(["bash", "docs/results/park.sh", "keep"], cwd=main, capture_output=True,
                           text=True, env=env)  # fmt: skip
    assert third.returncode == 0 and third.stdout.count("kept the weights of") == 1
    assert sh("git", "ls-files", "docs/results/comparison", cwd=main).split() == [str(kept.relative_to(main))]


def test_park_goes_on_when_the_weights_cannot_be_exported(repo, tmp_path):
    main, commit = repo
    wt = tmp_path / "frozen"
    sh("git", "worktree", "add", "-q", "--detach", str(wt), commit, cwd=main)
    fake_run(wt, "runs/repro/comparison/Pendulum-P/gruode/seed0", commit, 15000, finished=True)
    fake_run(wt, "runs/repro/comparison/Pendulum-P/gru/seed0", commit, 3000)
    results = main / "docs/results/comparison/runs/Pendulum-P/gruode/seed0"
    results.mkdir(parents=True)
    (results / "summary.json").write_text("{}")
    out = subprocess.run(["bash", "docs/results/park.sh", "park"], cwd=main, capture_output=True, text=True,
                         env={**os.environ, **GIT_ENV, "PYTHON": "false"})  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "keep: could not export the weights of" in out.stderr
    assert "at 3000 frames" in out.stdout
    assert (main / "parked" / commit / "runs/repro/comparison/Pendulum-P/gru/seed0").is_dir()
