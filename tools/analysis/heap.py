"""Giving the heap's free memory back to the system.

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


@cache
def _malloc_trim():
    """glibc's ``malloc_trim``, or None where the C library has none."""
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None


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
