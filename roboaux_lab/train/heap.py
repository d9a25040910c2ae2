"""The training process keeps freed memory in its heap instead of handing it back to the kernel.

An update allocates and frees the same tensors (hundreds of KB to a few MB) at every step. With
glibc's defaults a freed block above the mmap threshold is unmapped, or the heap's top trimmed,
and the next update faults the same pages in again: HalfCheetah's pack of 18 took ~520 minor
page faults per update, and ~30% of its update time (``bench/heap.py``). Fixed thresholds keep
those blocks in the heap; a block above ``MMAP_THRESHOLD`` (the replay buffers) is still mapped
on its own and returned when freed. Only where memory comes from changes: the same bits.
"""

from __future__ import annotations

import ctypes
import platform

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's <malloc.h>
MMAP_THRESHOLD = 64 << 20
TRIM_THRESHOLD = 512 << 20

_kept = False


def keep_heap() -> bool:
    """Set glibc's thresholds for this process (once); False where the C library is not glibc."""
    global _kept
    if _kept:
        return True
    if platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    # mallopt returns 1 on success; setting either threshold also stops glibc's dynamic
    # raising of the mmap threshold, which is what let the blocks bounce
    _kept = bool(libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) & bool(
        libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )
    return _kept
