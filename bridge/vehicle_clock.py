"""The vehicle's clock, as the bridge sees it: where the plan is indexed.

The vehicle stamps its telemetry with its own clock (``time_boot_ms``, ``time_usec``),
which a simulator may run faster than the wall clock (``--speedup``). The bridge
never indexes the trajectory by its own wall clock: it estimates the vehicle's time now
from the stamps it received, ``max_i(v_i + r · (now − w_i))`` over the latest stamps —
the least-delayed sample wins — with r, vehicle seconds per wall second, fitted over
the last two wall seconds (1 until there are enough samples).
"""

from __future__ import annotations

import time
from collections import deque

_RECENT = 16  # stamps the "least delayed" maximum looks at


class VehicleClock:
    """An estimate of the vehicle's clock (s) at any wall instant."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, float]] = deque()  # (wall_s, vehicle_s)
        self.rate = 1.0
        self.last_stamp_s: float | None = None
        self._best: float | None = None

    def observe(self, vehicle_s: float, wall_s: float | None = None) -> None:
        """A time stamp ``vehicle_s`` (s) received at ``wall_s`` (monotonic, s)."""
        wall_s = time.monotonic() if wall_s is None else wall_s
        if self.last_stamp_s is not None and vehicle_s + 1.0 < self.last_stamp_s:
            self._samples.clear()  # the vehicle rebooted: its clock restarted
        self.last_stamp_s = vehicle_s
        self._samples.append((wall_s, vehicle_s))
        while self._samples and wall_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        (w0, v0), (w1, v1) = self._samples[0], self._samples[-1]
        if w1 - w0 > 0.25 and v1 > v0:
            self.rate = (v1 - v0) / (w1 - w0)
        self._best = None  # recomputed on the next now()

    @property
    def valid(self) -> bool:
        return bool(self._samples)

    def now(self, wall_s: float | None = None) -> float:
        """The vehicle's time now (s); raises if nothing was ever received."""
        if not self._samples:
            raise RuntimeError("no time stamp received from the vehicle yet")
        wall_s = time.monotonic() if wall_s is None else wall_s
        if self._best is None:
            # v_i − r·w_i is what the max is over; it changes only when a stamp arrives.
            # Over the latest stamps only: enough to skip a delayed packet, and cheap.
            r, n = self.rate, len(self._samples)
            self._best = max(self._samples[i][1] - r * self._samples[i][0]
                             for i in range(max(0, n - _RECENT), n))
        return self._best + self.rate * wall_s

    def wall_delay(self, vehicle_dt_s: float) -> float:
        """Wall seconds that ``vehicle_dt_s`` of vehicle time take at the current rate."""
        return vehicle_dt_s / self.rate if self.rate > 0 else vehicle_dt_s
