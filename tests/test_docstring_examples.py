"""Every public class and function of the package has a docstring with an example.

The examples themselves run under ``pytest --doctest-modules`` (pyproject's addopts); this
checks that none is missing. Public: a module-level class or function whose name does not
start with ``_``, in a module whose path has no part starting with ``_`` (``__init__.py``
excepted). Methods are not required to have one (their class's example shows its use).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "torchrl_gruode"


def public_definitions(path: Path) -> list[tuple[str, int, str | None]]:
    """``(name, line, docstring)`` of each public module-level class and function in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    kinds = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)
    return [
        (node.name, node.lineno, ast.get_docstring(node))
        for node in tree.body
        if isinstance(node, kinds) and not node.name.startswith("_")
    ]


def public_modules() -> list[Path]:
    """The package's modules whose path has no private part."""
    return [
        path
        for path in sorted(PACKAGE.rglob("*.py"))
        if not any(part.startswith("_") and part != "__init__.py" for part in path.relative_to(PACKAGE).parts)
    ]


def missing_examples(path: Path, package: Path = PACKAGE) -> list[str]:
    """``"<file>:<line> <name>"`` for each public definition of ``path`` without a ``>>>`` example."""
    rel = path.relative_to(package.parent)
    return [f"{rel}:{line} {name}" for name, line, doc in public_definitions(path) if ">>>" not in (doc or "")]


def test_the_scan_finds_the_package_and_what_it_defines():
    modules = public_modules()
    assert PACKAGE / "ode.py" in modules and PACKAGE / "modules" / "gruode.py" in modules
    assert not any(p.name == "_gruode_scan.py" for p in modules)  # private modules are not scanned
    names = {name for name, _, _ in public_definitions(PACKAGE / "modules" / "gruode.py")}
    assert "GRUODEModule" in names


def test_missing_examples_reports_a_definition_without_one(tmp_path):
    fake = tmp_path / "torchrl_gruode"
    fake.mkdir()
    (fake / "thing.py").write_text(
        'def documented():\n    """Doc.\n\n    >>> 1\n    1\n    """\n\n'
        'def bare():\n    """No example."""\n\n'
        "class Silent:\n    pass\n\n"
        "def _private():\n    pass\n"
    )
    assert missing_examples(fake / "thing.py", fake) == ["torchrl_gruode/thing.py:8 bare", "torchrl_gruode/thing.py:11 Silent"]


@pytest.mark.parametrize("path", public_modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_every_public_definition_has_an_example(path):
    missing = missing_examples(path)
    assert not missing, "public definitions without a docstring example (>>>): " + ", ".join(missing)
