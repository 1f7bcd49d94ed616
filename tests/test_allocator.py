"""csc.extract.allocator: malloc keeps a drive's freed buffers (glibc), elsewhere untouched."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

from csc.extract.allocator import (
    M_MMAP_THRESHOLD,
    M_TOP_PAD,
    M_TRIM_THRESHOLD,
    MIB,
    tune,
)


def test_the_three_tunables_are_set() -> None:
    calls: list[tuple[int, int]] = []

    def mallopt(param: int, value: int) -> int:
        calls.append((param, value))
        return 1

    assert tune(mallopt) is True
    assert sorted(calls) == sorted(
        [(M_MMAP_THRESHOLD, 32 * MIB), (M_TRIM_THRESHOLD, 1024 * MIB), (M_TOP_PAD, 16 * MIB)]
    )


def test_a_refused_tunable_or_no_glibc_is_reported_not_raised() -> None:
    assert tune(lambda _param, _value: 0) is False
    assert tune(None) is False


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt only")
def test_glibc_accepts_them_where_a_drive_starts() -> None:
    """A fresh process (the setting is the process's): apply_budget tunes malloc once."""
    code = (
        "from csc.extract.allocator import keep_freed_memory\n"
        "from csc.extract.threads import ThreadBudget, apply_budget\n"
        "apply_budget(ThreadBudget(1, 'test'), detecting=False)\n"
        "print(keep_freed_memory.cache_info().currsize, keep_freed_memory())\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert done.stdout.split() == ["1", "True"]
