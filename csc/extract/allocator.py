"""Freed buffers kept for the next frame: glibc's malloc tuned for a drive's allocations.

A drive allocates the same large buffers again and again: decoded 1920 x 1208 frames
(7 MB), the detector's letterboxed batches and activations (up to 24 MB each at 608 px),
Winograd's tiles and products. By default glibc gives such buffers back to the kernel when
they are freed: those above its mmap threshold are unmapped, and the free tops of the
worker threads' heaps are trimmed or the heaps deleted. The next buffer of that size is
then fresh memory, and writing it takes a page fault on every 4 KB page. On the 1.5-minute
drive of `python -m bench realistic` (608 px) that was 3.4 M faults and 3-6 s of kernel
time, out of 40 s of CPU.

`keep_freed_memory` sets three of malloc's tunables (`mallopt`; the same as the
MALLOC_*_ environment variables, but set where the extraction starts):

* M_MMAP_THRESHOLD 32 MiB (glibc's largest): buffers up to 32 MB come from the heaps;
* M_TRIM_THRESHOLD 1 GiB: a heap's free top is kept;
* M_TOP_PAD 16 MiB: a thread's heap grows in larger steps and is not deleted when it
  empties (without it, 1.9 M faults; 64 MiB gave no fewer than 16, and 60 MB more RSS).

On that drive: 0.34 M faults and 1.2-2.6 s of kernel time; peak RSS within the noise
(1444 MB, against 1375-1464 MB untuned). Elsewhere (musl, macOS, Windows) malloc is left
as it is.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import platform
from collections.abc import Callable

log = logging.getLogger(__name__)

M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3  # glibc's malloc.h
MIB = 1 << 20
TUNABLES: tuple[tuple[int, int], ...] = (
    (M_MMAP_THRESHOLD, 32 * MIB),
    (M_TRIM_THRESHOLD, 1024 * MIB),
    (M_TOP_PAD, 16 * MIB),
)


def _glibc_mallopt() -> Callable[[int, int], int] | None:
    """glibc's mallopt, where this process runs on glibc."""
    if platform.libc_ver()[0] != "glibc":
        return None
    try:
        mallopt: Callable[[int, int], int] = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return None
    return mallopt


def tune(mallopt: Callable[[int, int], int] | None) -> bool:
    """Set TUNABLES with MALLOPT (None: not glibc); whether every one was accepted."""
    if mallopt is None:
        return False
    accepted = all(mallopt(param, value) == 1 for param, value in TUNABLES)
    if not accepted:
        log.debug("malloc: glibc refused a tunable; freed buffers may go back to the kernel")
    return accepted


@functools.cache
def keep_freed_memory() -> bool:
    """Tune this process's malloc to keep freed buffers (once); whether it could."""
    return tune(_glibc_mallopt())
