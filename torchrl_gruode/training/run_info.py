"""What a run folder records about itself: the code's commit, the command, versions, env ids, the config."""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

__all__ = ["git_state", "command_line", "package_versions", "write_run_info"]

PACKAGES = (
    "torchrl_gruode", "torch", "torchrl", "tensordict", "gymnasium", "mujoco", "pybullet",
    "pybullet_envs_gymnasium", "hydra-core", "numpy",
)  # fmt: skip


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a run depends on (``"missing"`` when absent).

    Examples:
        >>> versions = package_versions()
        >>> versions["python"].count(".") >= 1 and "torch" in versions
        True
    """
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "missing"
    return versions


def git_state(path: str | Path | None = None) -> dict[str, str | bool | None]:
    """The commit of the git checkout ``path`` belongs to, and whether its tracked files differ.

    ``path`` defaults to this package's own folder, so the answer describes the code
    that runs, wherever the command was started. ``dirty`` is True when a tracked
    file differs from the commit (untracked files do not count). Outside a git
    checkout (an installed wheel, a copy, no ``git`` program), or when ``path`` is
    not tracked by the checkout around it (a non-editable install inside a
    repository's virtual environment), both are ``None``.

    Examples:
        >>> import tempfile
        >>> git_state(tempfile.mkdtemp())
        {'commit': None, 'dirty': None}
        >>> state = git_state()
        >>> state["commit"] is None or len(state["commit"]) == 40
        True
    """
    unknown = {"commit": None, "dirty": None}
    path = Path(__file__).resolve().parent if path is None else Path(path).resolve()

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(
                ["git", "-C", str(path), *args], capture_output=True, text=True, timeout=10
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    if not path.is_dir() or git("ls-files", "--error-unmatch", ".") is None:
        return unknown  # not in a checkout, or not tracked by the checkout around it
    commit = git("rev-parse", "--verify", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    if commit is None or status is None:
        return unknown
    return {"commit": commit, "dirty": bool(status)}


def command_line() -> list[str]:
    """The full command line: the Python executable, then ``sys.argv``.

    Examples:
        >>> import sys
        >>> command_line()[0] == sys.executable
        True
    """
    return [sys.executable, *sys.argv]


def write_run_info(
    run_dir: str | Path, cfg, *, env_ids: dict[str, str], options: dict[str, Any],
    resumed_at: int | None = None,
) -> Path:  # fmt: skip
    """Write ``run_info.json``: git state, the command, versions, env ids and options, the config.

    Keys: ``git`` (``{"commit", "dirty"}``, see :func:`git_state`), ``command``
    (see :func:`command_line`), ``versions``, ``env_ids``, ``env_options``, ``config``:
    this start's; ``started_at``: the frames it started at (0, or ``resumed_at`` for a
    run resumed from a checkpoint). A resumed run also keeps ``earlier_starts``: the
    ``frames``, ``git`` and ``command`` of every earlier start, so that a resume is never
    undisclosed and a run continued by other code says which.

    Examples:
        >>> import json, tempfile
        >>> from omegaconf import OmegaConf
        >>> path = write_run_info(tempfile.mkdtemp(), OmegaConf.create({"seed": 0}),
        ...                       env_ids={"train": "Pendulum-V"}, options={})
        >>> json.loads(path.read_text())["env_ids"]
        {'train': 'Pendulum-V'}
        >>> path = write_run_info(path.parent, OmegaConf.create({"seed": 0}),
        ...                       env_ids={"train": "Pendulum-V"}, options={}, resumed_at=5000)
        >>> [start["frames"] for start in json.loads(path.read_text())["earlier_starts"]]
        [0]
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    info = {
        "git": git_state(),
        "command": command_line(),
        "versions": package_versions(),
        "env_ids": env_ids,
        "env_options": options,
        "config": OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else cfg,
        "started_at": 0 if resumed_at is None else int(resumed_at),
    }
    path = run_dir / "run_info.json"
    if resumed_at is not None:
        info["earlier_starts"] = _earlier_starts(path)
    path.write_text(json.dumps(info, indent=1, default=str))
    return path


def _earlier_starts(path: Path) -> list[dict[str, Any]]:
    """Every start ``path`` records: its own earlier starts, then the start it describes."""
    try:
        last = json.loads(path.read_text())
    except (OSError, ValueError):  # no readable record of the earlier start
        return [{"frames": None, "git": None, "command": None}]
    this = {"frames": last.get("started_at", 0), "git": last.get("git"), "command": last.get("command")}
    return [*last.get("earlier_starts", []), this]
