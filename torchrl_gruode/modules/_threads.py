"""Run tiny (batch-1) steps on one intra-op thread.

At batch size 1 every op is a few microseconds of work; with several intra-op
threads each op also pays their synchronisation (measured here: about 2x slower
per op with 2 threads). Switching the thread count costs well under a microsecond.
"""

from __future__ import annotations

import torch

__all__ = ["single_thread"]


class single_thread:  # noqa: N801 (used as a function: ``with single_thread():``)
    """Use one intra-op thread inside the block (when ``enabled``), then restore the count.

    A class rather than a ``contextlib`` generator: it is entered on every batch-1
    step, and the generator's setup costs about a microsecond.

    Examples:
        >>> import torch
        >>> before = torch.get_num_threads()
        >>> with single_thread():
        ...     torch.get_num_threads()
        1
        >>> torch.get_num_threads() == before
        True
    """

    __slots__ = ("_enabled", "_threads")

    def __init__(self, enabled: bool = True) -> None:
        self._enabled = enabled
        self._threads = 1

    def __enter__(self) -> None:
        if self._enabled:
            self._threads = torch.get_num_threads()
            if self._threads != 1:
                torch.set_num_threads(1)

    def __exit__(self, *exc) -> None:
        if self._threads != 1:
            torch.set_num_threads(self._threads)
