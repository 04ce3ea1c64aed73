"""training/allocator.py: glibc's malloc is told to keep freed memory (see also the
allocator_speed test in tests/test_benchmarks.py, which counts the page faults)."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

from torchrl_gruode.training.allocator import configure_allocator, retain_freed_memory

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"


def test_retain_takes_effect_exactly_where_the_c_library_is_glibc():
    # in a fresh process, so that this one keeps its allocator as it is
    code = (
        "from torchrl_gruode.training.allocator import configure_allocator as c; print(c('retain'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == str(GLIBC)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"mmap_threshold": (32 << 20) + 1}, "above glibc's limit"),
    ({"trim_threshold": -1}, "trim_threshold=-1 must be >= 0"),
    ({"top_pad": -5}, "top_pad=-5 must be >= 0"),
])  # fmt: skip
def test_bad_sizes_are_refused_before_anything_is_set(kwargs, message):
    with pytest.raises(ValueError, match=message):
        retain_freed_memory(**kwargs)


def test_system_leaves_the_allocator_alone_and_an_unknown_name_is_refused():
    assert configure_allocator("system") is False
    with pytest.raises(ValueError, match="allocator='tcmalloc' is not supported; choose one of"):
        configure_allocator("tcmalloc")
