"""One intra-op thread per test process: the suite runs in two pytest-xdist workers on two cores.

With torch's default (one thread per core) each worker would run two OpenMP threads, four on
two cores, and the tiny ops of the tests pay the threads' synchronisation: on the 2-core
machine this measured about 17% more CPU time (tests/modules and tests/objectives, 232 s
against 192 s). Set here, before any test module imports torch, so that the workers and the
subprocesses the tests start (recipes, benchmarks) inherit it; a value already set wins.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", os.environ["OMP_NUM_THREADS"])


def pytest_collect_file(file_path, parent):
    """Import the package before any of its files is collected (its first call comes first).

    pytest's importlib mode runs a file collected first under its own module object, and that
    file's imports (through ``torchrl_gruode/__init__.py``) then import it again, building a
    second copy of its classes (``pytest torchrl_gruode/objectives/recurrent.py`` alone saw two
    ``RecurrentLossMixin`` classes). A hook of collection, not a top-level import: pytest-xdist's
    controller collects nothing, and a top-level import there cost each run about 5 s.
    """
    import torchrl_gruode  # noqa: F401
