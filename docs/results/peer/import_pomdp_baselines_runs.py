"""Turn runs of pomdp-baselines' own code into run folders the analysis package reads.

The runs were made outside this project (their code at its commit 28cb5dd, their
example notebook's protocol; see pomdp-baselines-code/README.md). Each source folder
``<src>/seed<k>/`` holds what that driver logged: ``eval.csv`` (``frames,mean_return``
after each evaluation), ``config.json`` (seed, versions) and ``timing.txt``. This script
writes, per seed, ``<dest>/Pendulum-V/peer_lstm-td3/seed<k>/`` with
``logs/scalars/eval/return.csv`` and a ``run_info.json`` whose config names the task, the
seed and a variant of its own (``encoder.name=peer_lstm``, ``algo.name=td3``), and whose
``git.commit`` says whose code it was.

    python docs/results/peer/import_pomdp_baselines_runs.py /work/pb-run/runs \
        docs/results/peer/pomdp-baselines-code/runs [ENCODER_NAME [COMMIT]]

ENCODER_NAME (default ``peer_lstm``) names the variant (``<name>-td3``), COMMIT (default
their HEAD, 28cb5dd) the code that made the runs: e.g. ``peer_lstm_265c7bb`` and
``"pomdp-baselines 265c7bb (their code, not this project's)"`` for their first commit's.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

PEER_COMMIT = "pomdp-baselines 28cb5dd (their code, not this project's)"


def import_run(src: Path, dest_root: Path, name: str = "peer_lstm", commit: str = PEER_COMMIT) -> Path | None:
    """One seed's folder; None (with a message) when it logged no evaluation yet."""
    with open(src / "eval.csv") as f:
        rows = [(int(r["frames"]), float(r["mean_return"])) for r in csv.DictReader(f)]
    if not rows:
        print(f"{src}: no evaluation yet, skipped")
        return None
    meta = json.loads((src / "config.json").read_text())
    timing = dict(line.split() for line in (src / "timing.txt").read_text().splitlines() if line.strip())
    dest = dest_root / "Pendulum-V" / f"{name}-td3" / f"seed{meta['seed']}"
    (dest / "logs" / "scalars" / "eval").mkdir(parents=True, exist_ok=True)
    with open(dest / "logs" / "scalars" / "eval" / "return.csv", "w") as f:
        f.writelines(f"{frames},{value}\n" for frames, value in rows)
    info = {
        "git": {"commit": commit, "dirty": True},  # three compatibility edits (README)
        "command": ["example.ipynb's cells as a script", f"--seed {meta['seed']}", f"--frames {meta['frames']}"],
        "versions": {k: meta[k] for k in ("python", "torch", "gym", "numpy")},
        "timing": timing,
        "config": {
            "seed": meta["seed"],
            "env": {"name": "Pendulum-V", "options": {}},
            "encoder": {"name": name},
            "algo": {"name": "td3"},
        },
    }
    (dest / "run_info.json").write_text(json.dumps(info, indent=1) + "\n")
    return dest


def main(src_root: str, dest_root: str, name: str = "peer_lstm", commit: str = PEER_COMMIT) -> None:
    for src in sorted(Path(src_root).glob("seed*")):
        dest = import_run(src, Path(dest_root), name, commit)
        if dest is not None:
            print(dest)


if __name__ == "__main__":
    main(*sys.argv[1:5])
