"""Giving the heap's free memory back to the system, and keeping large blocks out of it.

A Python process that has let go of a flight's channels keeps their pages: glibc's
allocator holds freed memory for reuse, so what comes after (matplotlib's imports, a
figure's canvas) grows the resident size on top of it instead of into it. glibc's
``malloc_trim`` returns the free pages. Elsewhere (macOS, musl) there is no such call
and nothing is done.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
from functools import cache

#: glibc's ``mallopt`` parameter for the size from which a block is mapped on its own
_M_MMAP_THRESHOLD = -3
#: blocks from this size (bytes) are mapped on their own by ``map_large_blocks``
LARGE_BLOCK = 64 * 1024


@cache
def _libc():
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name) if name else None
    except OSError:
        return None


def map_large_blocks(threshold: int = LARGE_BLOCK) -> bool:
    """Have every block of ``threshold`` bytes or more (numpy arrays, a channel's
    columns) mapped on its own, so that freeing it gives its pages back at once; True if
    the C library could (glibc's ``mallopt``).

    glibc otherwise raises that threshold each time a mapped block is freed (up to
    32 MB), after which such blocks come from the heap and leave holes there when freed:
    an analysis's temporaries then stay in the process's memory, and the next step grows
    beside them. Call it once, before the work (``mintime analyze`` does)."""
    libc = _libc()
    mallopt = getattr(libc, "mallopt", None) if libc is not None else None
    return bool(mallopt and mallopt(_M_MMAP_THRESHOLD, int(threshold)))


@cache
def _malloc_trim():
    """glibc's ``malloc_trim``, or None where the C library has none."""
    return getattr(_libc(), "malloc_trim", None)


def give_back(collect: bool = True) -> bool:
    """Collect unreachable cycles (unless ``collect`` is False: what was let go is known
    to be free already), then return the heap's free pages to the system; True if the C
    library could (glibc). Costs milliseconds: call it after letting go of something
    large, not per record."""
    if collect:
        gc.collect()
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True
