"""An int64 column (a channel's time stamps in ns, its record numbers) kept as its first
value and the steps between its values, in int16 or int32 where every step fits.

A channel's stamps are large numbers (ns since 1970) that grow by small steps (a 50 Hz
channel: 2e7 ns), so its steps cost a half or a quarter of the stamps. :meth:`array`
gives the column back exactly (a cumulative sum in int64, modulo 2**64 as the steps were
taken), a new array on each call (or the column itself, where its steps did not fit):
hold it while it is used, not beside the column, and do not write into it.
"""

from __future__ import annotations

import numpy as np

#: the step types tried, smallest first
_STEP_TYPES = (np.int16, np.int32)


class DeltaColumn:
    """``DeltaColumn(a)`` holds ``a`` ([N] integers, as int64); ``array()`` is ``a``."""

    __slots__ = ("_first", "_steps", "_raw")

    def __init__(self, a) -> None:
        a = np.asarray(a, np.int64)
        self._raw: np.ndarray | None = a
        self._first, self._steps = 0, None
        if len(a) < 2:
            return
        steps = np.diff(a)   # int64, wrapping as the sum below wraps back
        lo, hi = int(steps.min()), int(steps.max())
        for dtype in _STEP_TYPES:
            info = np.iinfo(dtype)
            if info.min <= lo and hi <= info.max:
                self._first, self._steps, self._raw = int(a[0]), steps.astype(dtype), None
                return

    def __len__(self) -> int:
        return len(self._raw) if self._raw is not None else len(self._steps) + 1

    @property
    def nbytes(self) -> int:
        return (self._raw if self._raw is not None else self._steps).nbytes

    def array(self) -> np.ndarray:
        """The column ([N] int64; not to be written into)."""
        if self._raw is not None:
            return self._raw
        out = np.empty(len(self._steps) + 1, np.int64)
        out[0] = self._first
        np.cumsum(self._steps, dtype=np.int64, out=out[1:])
        out[1:] += self._first
        return out
