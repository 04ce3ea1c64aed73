"""docs/results/reproduce.sh: every training run its result targets would start composes with
the recipe's config and passes the recipe's range checks, so a typo in a run line fails here
and not hours into a campaign."""

from __future__ import annotations

import os
import subprocess
import warnings
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from torchrl_gruode.training.config import agent_kwargs, buffer_kwargs, env_spec
from torchrl_gruode.training.validate import validate_config

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "docs" / "results" / "reproduce.sh"
#: The targets of the result issues' campaigns.
TARGETS = ["comparison_classic", "comparison_irregular", "comparison_model_based", "meta",
           "precision", "peer_arms"]  # fmt: skip
SEP = "\x1f"


def run_lines(target: str, tmp_path: Path, **env: str) -> list[tuple[str, str, tuple[str, ...]]]:
    """(experiment, seeds, overrides) of every ``run`` the target calls, with ``run`` stubbed."""
    stub = SCRIPT.read_text().replace(
        "\nrun() {", f'\nrun() {{ local IFS="{SEP}"; echo "${{EXPERIMENT:-cpu_classic}}{SEP}$SEEDS{SEP}$*"; return; }}\n_run() {{', 1
    )
    script = tmp_path / "docs" / "results" / "reproduce.sh"  # its cd goes to tmp_path
    script.parent.mkdir(parents=True, exist_ok=True)
    script.write_text(stub)
    clean = {k: v for k, v in os.environ.items() if not k.endswith(("_FRAMES", "SEEDS", "_COMPARISON", "_PRECISION"))}
    out = subprocess.run(["bash", str(script), target], capture_output=True, text=True,
                         env={**clean, **env})  # fmt: skip
    assert out.returncode == 0, out.stderr
    lines = []
    for line in out.stdout.splitlines():
        experiment, seeds, _family, _label, *overrides = line.split(SEP)
        lines.append((experiment, seeds, tuple(overrides)))
    return lines


def test_the_comparisons_run_seed_by_seed_at_the_stated_budgets(tmp_path):
    lines = run_lines("comparison_classic", tmp_path)
    assert len(lines) == 4 * 4 * 5
    first_task = lines[:20]
    assert [s for _, s, _ in first_task] == [str(k) for k in range(5) for _ in range(4)]
    assert {o for _, _, ov in lines for o in ov if o.startswith("frames.total=")} == {
        "frames.total=15000", "frames.total=30000"}  # fmt: skip
    lines = run_lines("comparison_classic", tmp_path, PENDULUM_FRAMES="50000", SEEDS_COMPARISON="7")
    assert len(lines) == 16 and {s for _, s, _ in lines} == {"7"}
    assert "frames.total=50000" in lines[0][2]


@pytest.mark.parametrize("target", TARGETS)
def test_every_run_line_composes_and_passes_the_recipes_checks(target, tmp_path):
    lines = {(e, ov) for e, _, ov in run_lines(target, tmp_path)}  # seeds aside
    assert lines
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        for experiment, overrides in sorted(lines):
            cfg = compose("train", overrides=[f"experiment={experiment}", *overrides, "seed=0"])
            validate_config(cfg)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # e.g. an irregular task's arm without dt
                assert agent_kwargs(cfg) and buffer_kwargs(cfg)
            assert env_spec(cfg)[0] == cfg.env.name or "-F" in env_spec(cfg)[0]
