"""Run tiny (batch-1) steps on one intra-op thread.

At batch size 1 every op is a few microseconds of work; with several intra-op
threads each op also pays their synchronisation (measured here: about 2x slower
per op with 2 threads). Switching the thread count costs well under a microsecond.
"""

from __future__ import annotations

import contextlib

import torch

__all__ = ["single_thread"]


@contextlib.contextmanager
def single_thread(enabled: bool = True):
    """Use one intra-op thread inside the block (when ``enabled``), then restore the count.

    Examples:
        >>> import torch
        >>> before = torch.get_num_threads()
        >>> with single_thread():
        ...     torch.get_num_threads()
        1
        >>> torch.get_num_threads() == before
        True
    """
    threads = torch.get_num_threads()
    if not enabled or threads == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
