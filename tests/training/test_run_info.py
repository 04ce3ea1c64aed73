"""Provenance in run_info.json: the code's commit and dirty flag, the full command line, versions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

import torchrl_gruode
from torchrl_gruode.training.run_info import command_line, git_state, write_run_info


def git(repo: Path, *args: str) -> str:
    cmd = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t", *args]
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip()


@pytest.fixture
def repo(tmp_path) -> Path:
    """A checkout with one commit: ``pkg/mod.py`` tracked."""
    git(tmp_path, "init", "-q")
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "mod.py").write_text("x = 1\n")
    git(tmp_path, "add", "pkg/mod.py")
    git(tmp_path, "commit", "-q", "-m", "first")
    return tmp_path


def test_a_clean_checkout_gives_its_commit(repo):
    state = git_state(repo / "pkg")
    assert state == {"commit": git(repo, "rev-parse", "HEAD"), "dirty": False}
    assert len(state["commit"]) == 40


def test_a_changed_tracked_file_makes_it_dirty_an_untracked_one_does_not(repo):
    (repo / "pkg" / "notes.txt").write_text("untracked\n")
    assert git_state(repo / "pkg")["dirty"] is False
    (repo / "pkg" / "mod.py").write_text("x = 2\n")
    assert git_state(repo / "pkg")["dirty"] is True
    git(repo, "commit", "-q", "-am", "second")
    assert git_state(repo / "pkg") == {"commit": git(repo, "rev-parse", "HEAD"), "dirty": False}


def test_outside_a_checkout_both_are_null(tmp_path, repo):
    elsewhere = tmp_path.parent / (tmp_path.name + "_plain")
    elsewhere.mkdir()
    assert git_state(elsewhere) == {"commit": None, "dirty": None}
    # an untracked folder inside a checkout (a package installed into its .venv)
    (repo / ".venv" / "site-packages" / "pkg").mkdir(parents=True)
    assert git_state(repo / ".venv" / "site-packages" / "pkg") == {"commit": None, "dirty": None}
    assert git_state(repo / "missing") == {"commit": None, "dirty": None}


def test_without_a_git_program_both_are_null(repo, monkeypatch):
    monkeypatch.setenv("PATH", "")
    assert git_state(repo / "pkg") == {"commit": None, "dirty": None}


def test_each_resume_keeps_every_earlier_start(tmp_path, monkeypatch):
    cfg = OmegaConf.create({"seed": 0})
    for argv, resumed_at in ((["train.py"], None), (["train.py", "resume=true"], 300),
                             (["train.py", "resume=auto"], 700)):  # fmt: skip
        monkeypatch.setattr(sys, "argv", argv)
        path = write_run_info(tmp_path, cfg, env_ids={}, options={}, resumed_at=resumed_at)
    info = json.loads(path.read_text())
    assert info["started_at"] == 700 and info["command"][1:] == ["train.py", "resume=auto"]
    assert [(s["frames"], s["command"][1:]) for s in info["earlier_starts"]] == [
        (0, ["train.py"]), (300, ["train.py", "resume=true"]),
    ]  # fmt: skip
    # a fresh start over the folder (no checkpoint resumed) is a new record
    info = json.loads(write_run_info(tmp_path, cfg, env_ids={}, options={}).read_text())
    assert info["started_at"] == 0 and "earlier_starts" not in info
    # a resume whose earlier record is unreadable says so instead of inventing one
    path.write_text("{not json")
    info = json.loads(write_run_info(tmp_path, cfg, env_ids={}, options={}, resumed_at=5).read_text())
    assert info["earlier_starts"] == [{"frames": None, "git": None, "command": None}]


def test_run_info_records_the_package_commit_the_command_and_versions(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["recipes/train.py", "env=Pendulum-V", "seed=3"])
    path = write_run_info(tmp_path, OmegaConf.create({"seed": 3}), env_ids={"train": "x"}, options={})
    info = json.loads(path.read_text())
    assert info["command"] == [sys.executable, "recipes/train.py", "env=Pendulum-V", "seed=3"]
    assert info["command"] == command_line()
    package_dir = Path(torchrl_gruode.__file__).resolve().parent
    expected = subprocess.run(
        ["git", "-C", str(package_dir), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    assert set(info["git"]) == {"commit", "dirty"}
    if expected.returncode == 0:  # the tests run from a checkout (CI, development)
        assert info["git"]["commit"] == expected.stdout.strip()
        assert isinstance(info["git"]["dirty"], bool)
    else:
        assert info["git"] == {"commit": None, "dirty": None}
    assert info["versions"]["torchrl"].startswith("0.") and "python" in info["versions"]
    assert info["config"] == {"seed": 3} and info["env_ids"] == {"train": "x"}
