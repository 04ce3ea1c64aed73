"""What the context knows: a UMAP of z_t coloured by the hidden state, a ridge probe and controls.

    python recipes/latent.py ckpt_path=outputs/Pendulum-P/gruode-sac/seed0_20260101-120000
    python recipes/latent.py ckpt_path=<run>/checkpoints/step_0000050000 hidden=[theta_dot,theta]
    python recipes/latent.py 'ckpt_path="multirun/x/encoder=gru,seed=1"'  # quote = and , in paths

Composition only (the work is in :mod:`torchrl_gruode.analysis`): rebuild the agent of a
checkpoint (a run folder, its ``checkpoints`` folder, a checkpoint folder or ``state.pt``),
play ``episodes`` deterministic episodes of its evaluation env recording z_t (the actor's
context mean) and the full state (:func:`~torchrl_gruode.analysis.rollouts.collect`);
fit a ridge probe z_t -> hidden quantity on a seeded share of the episodes, score its R²
on the others (:func:`~torchrl_gruode.analysis.probe.probe`), and score the same probe on
the controls (:func:`~torchrl_gruode.analysis.probe.control_features`: o_t, o_t - o_(t-1),
[o_t, o_(t-1)], [o_t, a_(t-1), r_t], the angle difference on Pendulum-P; the
memoryless-context control is this recipe on an ``encoder=mlp`` run). Writes
``<name>.png/.pdf`` (UMAP coloured by each quantity, held-out predictions),
``<name>.json`` (R² per quantity and control, split, settings) and ``<name>.npz`` to
``out_dir`` (default ``<run folder>/latent/<checkpoint name>``), and prints
``probe_r2=<mean over quantities>`` last. Options: ``conf/latent.yaml``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_gruode import analysis as A
from torchrl_gruode.envs import env_info
from torchrl_gruode.training.restore import find_checkpoint, load_agent
from torchrl_gruode.training.validate import LATENT_RULES, validate_config


def analyse(ckpt_path: str | Path, **options: Any) -> dict[str, Any]:
    """Everything the command line does, ``options`` as ``conf/latent.yaml``; returns the json.

    Examples:
        >>> analyse("no/such/run")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        FileNotFoundError: no checkpoint at ckpt_path='no/such/run'...
    """
    defaults = OmegaConf.to_container(OmegaConf.load(Path(__file__).parents[1] / "conf" / "latent.yaml"))
    defaults.pop("hydra", None)
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise ValueError(f"latent.py takes no option {unknown}; its options are {sorted(defaults)} "
                         "(conf/latent.yaml)")  # fmt: skip
    o = {**defaults, **options}
    validate_config(o, LATENT_RULES)  # values, before any checkpoint is read
    if o["projection"] == "umap":
        check_umap_options(o["umap"] or {})
    state_path = find_checkpoint(ckpt_path)
    ckpt_dir = state_path.parent
    run_dir = ckpt_dir.parent.parent if ckpt_dir.parent.name == "checkpoints" else None
    torch.manual_seed(o["seed"])
    agent, env, cfg, state = load_agent(state_path, seed=o["seed"], expose_state=True)
    task, encoder = str(cfg.env.name), str(cfg.encoder.name)
    max_steps = int(o["max_steps"] or env_info(task)["max_steps"])
    A.hidden_names(task, o["hidden"])  # a quantity the task does not have fails before the rollouts
    data = A.collect(agent.policy, env, episodes=o["episodes"], max_steps=max_steps,
                     context_key=o["context_key"])  # fmt: skip
    p = A.probe_rollouts(data, task, o["hidden"], controls=o["controls"], seed=o["seed"],
                         train_fraction=o["train_fraction"], alpha=o["ridge_alpha"])  # fmt: skip
    keep = A.subsample(len(data["z"]), o["max_points"], o["seed"])
    embedding = A.project(data["z"][keep], method=o["projection"], seed=o["seed"],
                          **(o["umap"] or {}))  # fmt: skip
    out_dir = Path(o["out_dir"] or (run_dir / "latent" / ckpt_dir.name if run_dir else
                                    ckpt_dir / "latent"))  # fmt: skip
    title = f"{task} / {encoder} / seed {cfg.seed} / {state.get('frames', '?')} frames"
    fig = A.latent_figure(embedding, p["y"][keep], p["hidden"], p["result"], p["y"], title=title,
                          projection=o["projection"], color_scale=o["color_scale"],
                          controls={c: list(v.values()) for c, v in p["controls"].items()})  # fmt: skip
    files = A.save_figure(fig, out_dir, o["name"])
    summary = {
        "ckpt": str(state_path), "run_dir": str(run_dir) if run_dir else None,
        "frames": state.get("frames"), "task": task, "env": task, "encoder": encoder,
        "seed": cfg.seed, "context_key": o["context_key"],
        **{k: p[k] for k in ("hidden", "probe_r2", "r2", "r2_train", "controls")},
        "train_episodes": p["result"]["train_episodes"],
        "test_episodes": p["result"]["test_episodes"],
        "episodes": o["episodes"], "steps": len(data["z"]), "episode_returns": data["returns"],
        "settings": {k: o[k] for k in ("train_fraction", "ridge_alpha", "projection", "umap",
                                       "max_points", "color_scale")} | {
            "analysis_seed": o["seed"], "max_steps": max_steps},
    }  # fmt: skip
    (out_dir / f"{o['name']}.json").write_text(json.dumps(summary, indent=1))
    np.savez_compressed(out_dir / f"{o['name']}.npz", hidden=p["y"],
                        **{k: data[k] for k in ("z", "state", "episode", "observation")})  # fmt: skip
    summary["files"] = [*map(str, files), str(out_dir / f"{o['name']}.json"),
                        str(out_dir / f"{o['name']}.npz")]  # fmt: skip
    return summary


def check_umap_options(options: dict[str, Any]) -> None:
    """Raise unless every key of ``options`` is a ``umap.UMAP`` argument (a misspelt one would
    otherwise be dropped or fail only after the rollouts).

    Examples:
        >>> check_umap_options({"n_neighbors": 5})
        >>> check_umap_options({"n_neighbours": 5})  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: umap.n_neighbours is not an option of umap.UMAP; its options are [...]
    """
    import inspect

    try:
        import umap
    except ImportError:  # pragma: no cover - the projection names the install then
        return
    # compatibility_layout exists from umap-learn 0.6 on; older versions drop it (with a warning)
    known = set(inspect.signature(umap.UMAP).parameters) | {"compatibility_layout"}
    for key in options:
        if key not in known:
            raise ValueError(f"umap.{key} is not an option of umap.UMAP; its options are {sorted(known)}")


def run(cfg: DictConfig) -> float:
    """:func:`analyse` with the options of ``cfg``; prints the R² lines, returns the probe's."""
    c = OmegaConf.to_container(cfg, resolve=True)
    summary = analyse(c.pop("ckpt_path"), **c)
    for control, values in summary["controls"].items():
        print(f"control_r2[{control}]=" + ", ".join(f"{k}: {v:.4f}" for k, v in values.items()))
    if len(summary["r2"]) > 1:
        for key, value in summary["r2"].items():
            print(f"probe_r2[{key}]={value:.4f}")
    print(f"probe_r2={summary['probe_r2']:.4f}")
    print("wrote " + ", ".join(summary["files"]), file=sys.stderr)
    return summary["probe_r2"]


@hydra.main(version_base="1.3", config_path="../conf", config_name="latent")
def main(cfg: DictConfig) -> float:
    """The command line: ``python recipes/latent.py ckpt_path=<run or checkpoint> [key=value]``."""
    return run(cfg)


if __name__ == "__main__":
    main()
