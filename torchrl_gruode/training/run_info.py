"""What a run folder records about itself: package versions, env ids, the resolved config."""

from __future__ import annotations

import json
import platform
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

__all__ = ["package_versions", "write_run_info"]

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


def write_run_info(run_dir: str | Path, cfg, *, env_ids: dict[str, str], options: dict[str, Any]) -> Path:
    """Write ``run_info.json``: versions, the exact env ids and options, the command, the config.

    Examples:
        >>> import json, tempfile
        >>> from omegaconf import OmegaConf
        >>> path = write_run_info(tempfile.mkdtemp(), OmegaConf.create({"seed": 0}),
        ...                       env_ids={"train": "Pendulum-V"}, options={})
        >>> json.loads(path.read_text())["env_ids"]
        {'train': 'Pendulum-V'}
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    info = {
        "versions": package_versions(),
        "env_ids": env_ids,
        "env_options": options,
        "command": sys.argv,
        "config": OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else cfg,
    }
    path = run_dir / "run_info.json"
    path.write_text(json.dumps(info, indent=1, default=str))
    return path
