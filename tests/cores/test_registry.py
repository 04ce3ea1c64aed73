"""The registry's contract, and no branch on a core's name outside the core's own file."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import torchrl_gruode
from torchrl_gruode.cores import CORES, Core, get_core, list_cores, register_core
from torchrl_gruode.modules.encoders import ContextEncoder

PACKAGE = Path(torchrl_gruode.__file__).parent


def test_public_names():
    assert torchrl_gruode.register_core is register_core and torchrl_gruode.get_core is get_core
    assert tuple(CORES) == list_cores() and "gru" in CORES and "rnn" not in CORES


def test_register_errors_name_the_bad_value():
    with pytest.raises(ValueError, match="name='not a name'"):
        register_core("not a name")
    with pytest.raises(TypeError, match=r"register_core\('x'\) decorates Core subclasses, got <class 'int'>"):
        register_core("x")(int)
    with pytest.raises(ValueError, match="a core named 'gru' is already registered"):
        register_core("gru")(type("Other", (Core,), {}))
    with pytest.raises(ValueError, match="unknown core='rnn'; choose one of"):
        get_core("rnn")
    with pytest.raises(ValueError, match="unknown encoder core='rnn'"):
        ContextEncoder(3, 1, core="rnn")


def test_replace_restores():
    original = get_core("mlp")
    other = type("OtherMLP", (Core,), {})
    try:
        register_core("mlp", replace=True)(other)
        assert get_core("mlp") is other and list_cores() == ("gruode", "gru", "lstm", "mlp")
    finally:
        register_core("mlp", replace=True)(original)
    assert get_core("mlp") is original


def _core_name_comparisons(path: Path) -> list[str]:
    """``== "gru"``, ``in ("gru", ...)`` and the like in a file's code (docstrings excluded)."""
    hits = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Compare | ast.Dict | ast.MatchValue):
            for sub in ast.walk(node):
                if isinstance(sub, ast.Constant) and sub.value in ("gruode", "gru", "lstm", "mlp"):
                    hits.append(f"{path.name}:{sub.lineno} {sub.value!r}")
    return hits


@pytest.mark.parametrize("path", ["modules/encoders.py", "modules/acting.py", "agents.py", "training/config.py"])
def test_no_branch_on_a_core_name(path):
    assert _core_name_comparisons(PACKAGE / path) == []


def test_the_check_finds_a_branch(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text('def f(core):\n    """gru"""\n    return 1 if core == "lstm" else 2\n')
    assert _core_name_comparisons(bad) == ["bad.py:3 'lstm'"]


def _private_imports(path: Path, own: str | None = None) -> list[str]:
    """``from a.b import _x`` and ``from a._b import x`` where ``a.b`` is not the file's package."""
    if own is None:
        own = ".".join(("torchrl_gruode", *path.relative_to(PACKAGE).parent.parts))
    hits = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module != "__future__":
            parts = node.module.split(".")
            package = ".".join(parts[:-1]) if parts[-1].startswith("_") else node.module
            private = any(p.startswith("_") for p in parts)
            private = private or any(a.name.startswith("_") for a in node.names)
            if private and package != own:
                hits.append(f"{path.name}:{node.lineno} {node.module}")
    return hits


@pytest.mark.parametrize("pattern", ["ode.py", "modules/*.py", "cores/*.py"])
def test_no_private_name_imported_across_packages(pattern):
    files = sorted(PACKAGE.glob(pattern))
    assert files and [hit for path in files for hit in _private_imports(path)] == []


def test_the_private_import_check_finds_one(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        "from torch.distributions.normal import _standard_normal\n"
        "from torchrl_gruode.modules._threads import single_thread\n"
        "from torchrl_gruode.cores._fast import x\n"
    )
    assert _private_imports(bad, own="torchrl_gruode.cores") == [
        "bad.py:1 torch.distributions.normal", "bad.py:2 torchrl_gruode.modules._threads",
    ]  # fmt: skip
