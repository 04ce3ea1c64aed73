"""Keep freed memory in the process, so that large CPU tensors do not page-fault on every update.

PyTorch's CPU allocator is the C library's ``malloc``. glibc serves a block above its mmap
threshold (128 KiB at first, raised dynamically up to 32 MiB) with a fresh ``mmap`` and
gives it back to the kernel on ``free``; below it, freed memory at the heap's top goes back
once it exceeds the trim threshold. Either way the next tensor of that size starts on new
pages, and its first write takes a page fault per 4 KiB page (the kernel zeroes each page).
An update at the task families' settings on Pendulum (32 whole episodes of 200 steps)
allocates many tensors of 1-10 MiB (``[200, 32, 128]`` states and gradients, the Euler
sub-steps' ``[200, 3, 32, 128]``). Measured with benchmarks/allocator_speed.py (the
recipe's agents and batch, one thread, nothing else running; an AMD EPYC with AVX2, medians
of 15 updates in 3 alternating rounds): glibc's defaults took 44,754 minor page faults per
GRU-ODE SAC update (``fill_``, ``copy_`` and ``cat`` into fresh buffers ran at 1-2 GB/s),
with the settings below 0; the update went from 1345.1 to 1182.6 ms (0.879), GRU's from
770.9 to 719.9 (0.934), the memoryless agent's 398.6 to 404.7 (level); peak RSS unchanged.
glibc's defaults do not behave the same in every process (18,736-46,334 faults per update
in 9 of the 10 processes whose counts were printed, 0 in one); with these settings it is 0
to a few thousand per update after the first (while the heap still grows now and then),
mostly 0.

:func:`retain_freed_memory` sets glibc's ``M_MMAP_THRESHOLD`` (to its 32 MiB maximum),
``M_TRIM_THRESHOLD`` and ``M_TOP_PAD`` through ``mallopt``, as the environment variables
``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_`` and ``MALLOC_TOP_PAD_`` would at
start-up: freed blocks stay in the heap and are reused. The cost is memory: the process
keeps up to the trim threshold of freed heap. Numerics are unchanged. Elsewhere (macOS,
Windows, musl) it does nothing and says so by returning False; an allocator preloaded in
place of glibc's (jemalloc, tcmalloc) does its own caching.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

__all__ = ["ALLOCATORS", "configure_allocator", "retain_freed_memory"]

#: Values of the config's ``allocator``: ``retain`` (:func:`retain_freed_memory`) or
#: ``system`` (the C library's defaults, untouched).
ALLOCATORS = ("retain", "system")

_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3  # glibc's malloc.h
_MMAP_THRESHOLD_MAX = 32 << 20  # glibc's DEFAULT_MMAP_THRESHOLD_MAX on 64-bit systems
_log = logging.getLogger(__name__)


def _glibc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
        libc.gnu_get_libc_version  # noqa: B018 (glibc only)
        libc.mallopt  # noqa: B018
    except (OSError, AttributeError):
        return None
    return libc


def retain_freed_memory(
    *,
    mmap_threshold: int = _MMAP_THRESHOLD_MAX,
    trim_threshold: int = 1 << 30,
    top_pad: int = 64 << 20,
) -> bool:
    """Make glibc's malloc keep freed memory for reuse; False where the C library is not glibc.

    Args:
        mmap_threshold: blocks at least this large (bytes) still get their own ``mmap``;
            at most 32 MiB (glibc's limit).
        trim_threshold: free memory at the heap's top beyond this goes back to the kernel.
        top_pad: extra bytes asked of the kernel whenever the heap grows.

    Raises:
        ValueError: a size that is negative, or ``mmap_threshold`` above 32 MiB.

    Examples:
        >>> import torch
        >>> retain_freed_memory() in (True, False)  # True on Linux with glibc
        True
        >>> torch.ones(200, 32, 128).sum().item()  # numerics are the allocator's business only
        819200.0
        >>> retain_freed_memory(mmap_threshold=64 << 20)
        Traceback (most recent call last):
        ...
        ValueError: mmap_threshold=67108864 is above glibc's limit of 33554432 bytes (32 MiB)
    """
    for name, value in (
        ("mmap_threshold", mmap_threshold),
        ("trim_threshold", trim_threshold),
        ("top_pad", top_pad),
    ):
        if value < 0:
            raise ValueError(f"{name}={value} must be >= 0 bytes")
    if mmap_threshold > _MMAP_THRESHOLD_MAX:
        raise ValueError(
            f"mmap_threshold={mmap_threshold} is above glibc's limit of {_MMAP_THRESHOLD_MAX} bytes (32 MiB)"
        )
    libc = _glibc()
    if libc is None:
        return False
    return all(
        libc.mallopt(option, ctypes.c_int(min(value, 2**31 - 1))) == 1
        for option, value in ((_M_MMAP_THRESHOLD, mmap_threshold), (_M_TRIM_THRESHOLD, trim_threshold),
                              (_M_TOP_PAD, top_pad))
    )  # fmt: skip


def configure_allocator(allocator: str) -> bool:
    """Apply the config's ``allocator`` (:data:`ALLOCATORS`); True when the allocator was tuned.

    Raises:
        ValueError: ``allocator`` not in :data:`ALLOCATORS`.

    Examples:
        >>> configure_allocator("system")
        False
        >>> configure_allocator("cached")
        Traceback (most recent call last):
        ...
        ValueError: allocator='cached' is not supported; choose one of ('retain', 'system')
    """
    if allocator not in ALLOCATORS:
        raise ValueError(f"allocator={allocator!r} is not supported; choose one of {ALLOCATORS}")
    if allocator == "system":
        return False
    tuned = retain_freed_memory()
    if not tuned:
        _log.info("allocator='retain' has no effect here: the C library is not glibc")
    return tuned
