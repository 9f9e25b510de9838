"""The vehicle's clock, as the bridge sees it: where the plan is indexed.

The vehicle stamps its telemetry with its own clock (``time_boot_ms``, ``time_usec``),
which a simulator may run faster than the wall clock (``--speedup``). The bridge never
indexes the trajectory by its own wall clock: it estimates the vehicle's time now from
the stamps it received.

A stamp ``v`` read at wall time ``w`` was sent ``d ≥ 0`` earlier, so with the vehicle
running at ``r`` vehicle seconds per wall second, ``v − r·w = b − r·d`` for the true
offset ``b``: the least-delayed stamp has the largest ``v − r·w``. The estimate keeps,
for each ``BIN_S`` of wall time over the last ``window_s``, the stamp with the largest
``v − r·w`` (the *envelope*); ``r`` is the least-squares slope through those stamps and
the offset is the largest over the window::

    now(w) = max_i (v_i − r·w_i) + r·w

A backlog of delayed stamps, as after the bridge was descheduled for a while and then
reads what queued up, therefore never pulls the estimate back: the stamps read before
the stall are still in the window. (On UDP the link passes the kernel's arrival time
as ``w``, so a backlog does not delay the stamps at all; the envelope still takes out
the vehicle's own output jitter, and serves links read without arrival times.) Only a
vehicle reboot (its clock restarting) resets it. A vehicle that slows down (a simulator
that cannot keep its speed-up) is followed within one window, as the old envelope stamps
leave it.

Only stamps that mean the vehicle's clock *now* are observed (``bridge.stamps``: PX4 also
sends the time of an old sample, of a past event, UTC, or 0 for "unknown"); among those,
one more than ``REBOOT_BACK_S`` older than the last is the vehicle's clock restarting.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable

BIN_S = 0.25  # wall seconds per envelope bin: one kept stamp per bin
#: a "now" stamp this far (s) behind the last one is a reboot: PX4's come within ~0.1 s
#: of each other whatever their order on the link
REBOOT_BACK_S = 1.0


class VehicleClock:
    """An estimate of the vehicle's clock (s) at any instant of the link's clock
    (``time_source``: ``time.monotonic`` by default, the vehicle's own in lockstep)."""

    def __init__(self, window_s: float = 2.0,
                 time_source: Callable[[], float] = time.monotonic) -> None:
        self.window_s = window_s
        self._time = time_source
        self._bins: deque[list[float]] = deque()   # [bin index, wall_s, vehicle_s]
        self.rate = 1.0                            # vehicle seconds per wall second
        self.rate_fitted = False                   # rate is still the 1.0 guess until then
        self.last_stamp_s: float | None = None
        self._offset = -math.inf                   # max over the bins of v − r·w
        #: clock restarts seen, and the last one's (stamp before, stamp after) in s
        self.reboots = 0
        self.last_reboot: tuple[float, float] | None = None

    def observe(self, vehicle_s: float, wall_s: float | None = None) -> None:
        """A "now" stamp ``vehicle_s`` (s) received at ``wall_s`` (monotonic, s)."""
        wall_s = self._time() if wall_s is None else wall_s
        if self.last_stamp_s is not None and vehicle_s + REBOOT_BACK_S < self.last_stamp_s:
            self._bins.clear()  # the vehicle rebooted: its clock restarted
            self._offset = -math.inf
            self.rate_fitted = False
            self.reboots += 1
            self.last_reboot = (self.last_stamp_s, vehicle_s)
        self.last_stamp_s = vehicle_s
        bins, r = self._bins, self.rate
        if bins and wall_s < bins[-1][1]:
            wall_s = bins[-1][1]  # read times are monotonic; never let one go back
        index = math.floor(wall_s / BIN_S)
        if bins and bins[-1][0] == index:
            last = bins[-1]
            b = vehicle_s - r * wall_s
            if b > last[2] - r * last[1]:
                last[1], last[2] = wall_s, vehicle_s
                if b > self._offset:
                    self._offset = b
            return
        bins.append([index, wall_s, vehicle_s])
        oldest = index - math.ceil(self.window_s / BIN_S)
        while bins[0][0] < oldest:
            bins.popleft()
        self._refit()

    def _refit(self) -> None:
        """The rate through the envelope stamps, then the offset (once per bin)."""
        bins = self._bins
        n = len(bins)
        if n >= 3 and bins[-1][1] - bins[0][1] > BIN_S:
            # least squares through the envelope, leaving out the newest bin: it has
            # only its first stamp yet, which may be a delayed one
            pts = [(w, v) for _, w, v in list(bins)[:-1]]
            mw = sum(w for w, _ in pts) / len(pts)
            mv = sum(v for _, v in pts) / len(pts)
            sww = sum((w - mw) ** 2 for w, _ in pts)
            if sww > 0.0:
                slope = sum((w - mw) * (v - mv) for w, v in pts) / sww
                if slope > 0.0:
                    self.rate = slope
                    self.rate_fitted = True
        r = self.rate
        self._offset = max(v - r * w for _, w, v in bins)

    @property
    def valid(self) -> bool:
        return bool(self._bins)

    def now(self, wall_s: float | None = None) -> float:
        """The vehicle's time now (s); raises if nothing was ever received."""
        if not self._bins:
            raise RuntimeError("no time stamp received from the vehicle yet")
        wall_s = self._time() if wall_s is None else wall_s
        return self._offset + self.rate * wall_s

    def wall_delay(self, vehicle_dt_s: float) -> float:
        """Wall seconds that ``vehicle_dt_s`` of vehicle time take at the current rate."""
        return vehicle_dt_s / self.rate if self.rate > 0 else vehicle_dt_s
