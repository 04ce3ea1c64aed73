"""TorchRL's own GRUModule tests, run with GRUODEModule swapped in.

Runs the GRU tests of a pytorch/rl checkout's ``test/modules/test_rnn.py``
(``-k "GRU or gru"``) with ``torchrl.modules.GRUModule`` replaced, before the test
file is imported, by :class:`SwappedGRUModule`: ``GRUModule``'s constructor mapped
onto :class:`~torchrl_gruode.modules.GRUODEModule` with ``dt=0`` (the ODE does
nothing, so a GRU-ODE step is a GRU step given the same GRU weights) and one Euler
step. Only the constructor is mapped: the backend arguments (``recurrent_backend``,
``recurrent_compute_dtype``, ``recurrent_recompute``, ``recurrent_matmul_precision``)
are accepted and ignored (GRUODEModule has one backend), and a ``gru=nn.GRU(...)``
argument gives its sizes and weights. Five tests read the module's ``nn.GRU``
(``module.gru``) as their reference; the adapter's read-only :attr:`SwappedGRUModule.gru`
returns an ``nn.GRU`` holding a copy of the cells' current weights for them (the
GRU-ODE module itself has one cell per layer). TorchRL's internals are not patched, so a
test that passes is one a user's pipeline would pass with the module swapped.

It prints the pytest summary, then one line per failing test with the first line
of its error, so each exception can be given its reason. TorchRL's test folder is
not shipped with the package: pass a checkout of the release matching the
installed torchrl (its ``test/`` folder and ``conftest.py``).

    python benchmarks/torchrl_rnn_swap.py /path/to/pytorch-rl [--baseline] [-k EXPR]

``--baseline`` runs the same selection with TorchRL's GRUModule (no swap).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torch import nn

from torchrl_gruode.modules import GRUODEModule

__all__ = ["SwappedGRUModule", "main"]


class SwappedGRUModule(GRUODEModule):
    """``GRUModule``'s constructor on a GRU-ODE module with ``dt=0`` (a GRU).

    Examples:
        >>> m = SwappedGRUModule(3, 8, in_key="x", out_key="h")
        >>> m.dt, m.in_keys[:2]
        (0.0, ['x', 'recurrent_state'])
        >>> g = nn.GRU(3, 8, batch_first=True)
        >>> m = SwappedGRUModule(gru=g, in_key="x", out_key="h")
        >>> bool((m.cells[0].gru_cell.weight_hh == g.weight_hh_l0).all())
        True
        >>> bool((m.gru.weight_ih_l0 == g.weight_ih_l0).all())
        True
    """

    def __init__(
        self,
        input_size: int | None = None,
        hidden_size: int | None = None,
        num_layers: int = 1,
        bias: bool = True,
        batch_first: bool = True,
        dropout: float = 0.0,
        bidirectional: bool = False,
        python_based: bool = False,
        recurrent_backend: str = "pad",
        recurrent_compute_dtype: torch.dtype = torch.float32,
        recurrent_recompute: str = "none",
        recurrent_matmul_precision: str = "auto",
        *,
        in_key=None,
        in_keys=None,
        out_key=None,
        out_keys=None,
        device=None,
        gru: nn.GRU | None = None,
        default_recurrent_mode: bool | None = None,
    ):
        if gru is not None:
            if input_size is not None or hidden_size is not None:
                raise ValueError("gru and input_size/hidden_size cannot be passed together")
            input_size, hidden_size, num_layers = gru.input_size, gru.hidden_size, gru.num_layers
            bias, batch_first, dropout = gru.bias, gru.batch_first, gru.dropout
            bidirectional = gru.bidirectional
        super().__init__(
            input_size, hidden_size, num_layers, bias, batch_first, dropout, bidirectional,
            python_based, in_key=in_key, in_keys=in_keys, out_key=out_key, out_keys=out_keys,
            device=device, default_recurrent_mode=default_recurrent_mode, dt=0.0, steps=1,
        )  # fmt: skip
        if gru is not None:
            with torch.no_grad():
                for mine, theirs in _weight_pairs(self.cells, gru):
                    mine.copy_(theirs)

    @property
    def gru(self) -> nn.GRU:
        """An ``nn.GRU`` with a copy of the cells' weights: the reference at ``dt=0``."""
        first = self.cells[0].gru_cell
        bias = first.bias_ih is not None
        gru = nn.GRU(first.input_size, first.hidden_size, len(self.cells), bias=bias,
                     batch_first=True)  # fmt: skip
        with torch.no_grad():
            for mine, theirs in _weight_pairs(self.cells, gru):
                theirs.copy_(mine)
        return gru.to(first.weight_hh.device)


def _weight_pairs(cells, gru: nn.GRU):
    """``(cell parameter, nn.GRU parameter)`` of every layer: the same weights in each layout."""
    names = ("weight_ih", "weight_hh") + (("bias_ih", "bias_hh") if gru.bias else ())
    for layer, cell in enumerate(cells):
        for name in names:
            yield getattr(cell.gru_cell, name), getattr(gru, f"{name}_l{layer}")


class _Swap:
    """A pytest plugin that swaps the public ``GRUModule`` names before collection."""

    def pytest_configure(self, config):
        import torchrl.modules
        import torchrl.modules.tensordict_module

        torchrl.modules.GRUModule = SwappedGRUModule
        torchrl.modules.tensordict_module.GRUModule = SwappedGRUModule


class _Report:
    """Collects each failing test's first error line."""

    def __init__(self):
        self.failures: list[tuple[str, str]] = []

    def pytest_runtest_logreport(self, report):
        if report.failed:
            text = str(report.longrepr).splitlines()
            first = next((line for line in text if line.startswith("E ")), text[-1] if text else "")
            self.failures.append((report.nodeid, first.strip()))


def main(argv: list[str] | None = None) -> int:
    """Run TorchRL's GRU tests with the swap; return pytest's exit code.

    Examples:
        >>> main(["/nonexistent"])
        Traceback (most recent call last):
        ...
        FileNotFoundError: no /nonexistent/test/modules/test_rnn.py: pass a pytorch/rl checkout
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkout", type=Path, help="a pytorch/rl checkout (its test/ folder)")
    parser.add_argument("--baseline", action="store_true", help="TorchRL's GRUModule, no swap")
    parser.add_argument("-k", default="GRU or gru", help="pytest -k selection")
    args = parser.parse_args(argv)
    test_file = args.checkout / "test" / "modules" / "test_rnn.py"
    if not test_file.is_file():
        raise FileNotFoundError(f"no {test_file}: pass a pytorch/rl checkout")
    import pytest

    report = _Report()
    plugins = [report] if args.baseline else [_Swap(), report]
    code = pytest.main(
        [str(test_file), "-q", "-k", args.k, "-p", "no:cacheprovider", f"--rootdir={args.checkout}"],
        plugins=plugins,
    )
    print(f"\n{len(report.failures)} failing ({'GRUModule' if args.baseline else 'swapped'}):")
    for nodeid, first in report.failures:
        print(f"  {nodeid.split('::', 1)[-1]}: {first[:200]}")
    return int(code)


if __name__ == "__main__":
    sys.exit(main())
