"""Is the flight being flown correctly? The live checks that end a broken flight loudly.

A flight over MAVLink is only as good as its timing: the bridge indexes the plan by the
vehicle's clock, so a bridge that falls behind the vehicle's telemetry, a setpoint
stream with holes, or a clock estimate that runs ahead of the vehicle all turn into a
reference in the wrong place, and the vehicle chases it, while every command still
succeeds: without these checks such a flight ends "complete". The monitor watches, in
vehicle seconds and metres:

- **tracking**: the vehicle's own estimate (LOCAL_POSITION_NED, at its stamp) against the
  plan at that instant, 3D distance (m);
- **timing** of the reference, the worst of
  - *clock lead*: how far the clock estimate stood ahead of a stamp when it arrived:
    how far ahead of the vehicle the reference is being streamed (a vehicle that
    stalls or slips its clock);
  - *setpoint gap*: a setpoint interval beyond one period: how long the vehicle flew on
    a stale reference;
- **backlog**: how long telemetry waited in the bridge between its arrival (the
  kernel's stamp) and its handling, times the clock rate: how old the state is that
  the bridge acts on (a bridge short of CPU; left to grow, the socket overflows);
- **vehicle**: the vehicle's clock rate against the speed-up it announced (a PX4
  SITL's speed factor, ``bridge.startup_pace.sitl_speed_factor``) and its own load
  (SYS_STATUS.load). These only warn: the
  bridge follows the vehicle's clock, so a vehicle slower than announced flies the
  plan correctly, only slower; what such a vehicle breaks shows up as timing.

Each of tracking, timing and backlog has two thresholds (``MonitorLimits``): past
``warn`` the flight says so (an event in the log and a progress line, at most every
``report_every_s``); past ``abort`` for ``sustain_s`` of vehicle time and
``sustain_wall_s`` of wall time, or for half of the last two seconds of wall time in
bouts (``DUTY_ABORT``), ``abort_reason`` says why and the flight ends in HOLD with
``ExitCode.DEGRADED``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

#: the range (vehicle s) of the timing thresholds derived from a plan's speed: a slow plan
#: still may not lag by more than the upper end (the paper's 0.2 m/s: 2.5 s warn, 5 s
#: abort), a fast one is not held to less than the lower (3 m/s: 0.17 s and 0.67 s)
TIMING_RANGE_S = (0.1, 5.0)


#: a figure past its abort threshold for this share of the last DUTY_WINDOW_WALL_S of wall
#: time ends the flight too, though it never stayed past for ``sustain_s`` at a stretch:
#: a bridge descheduled 300 ms in every 400 ms catches up in each gap, yet flies 0.8 m off
DUTY_ABORT = 0.5
DUTY_WINDOW_WALL_S = 2.0


@dataclass(frozen=True)
class MonitorLimits:
    """Thresholds of the live checks (m, vehicle s, ratios)."""

    tracking_warn_m: float = 0.5
    tracking_abort_m: float = 2.0
    #: None: derived from the plan's top speed V (``timing_limits``): the time in which
    #: the plan moves the tracking thresholds, since a reference late (or early) by Δt
    #: stands up to V·Δt from where it should be
    timing_warn_s: float | None = None
    timing_abort_s: float | None = None
    backlog_warn_s: float = 0.5
    backlog_abort_s: float = 2.0
    #: how long a figure must stay past its abort threshold to end the flight: this much
    #: vehicle time and at least ``sustain_wall_s`` of wall time, so that a host hiccup
    #: (a vehicle descheduled for a few tens of ms, seconds of vehicle time at a high
    #: speed-up) is ridden out and reported, while a flight that stays broken ends
    sustain_s: float = 1.0
    sustain_wall_s: float = 0.5
    #: the vehicle's clock rate / its announced speed-up below which it is said to lag
    vehicle_rate_warn: float = 0.9
    #: the vehicle's own load (SYS_STATUS.load, share of its loop's time) to warn at
    vehicle_load_warn: float = 0.95
    #: wall seconds between two reports of the same figure
    report_every_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("tracking_warn_m", "tracking_abort_m", "timing_warn_s",
                     "timing_abort_s", "backlog_warn_s", "backlog_abort_s", "sustain_s",
                     "sustain_wall_s", "report_every_s"):
            value = getattr(self, name)
            if value is None and name.startswith("timing"):
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        timing = (self.timing_warn_s, self.timing_abort_s)
        if self.tracking_warn_m > self.tracking_abort_m or \
                (None not in timing and timing[0] > timing[1]) or \
                self.backlog_warn_s > self.backlog_abort_s:
            raise ValueError("a warn threshold must not exceed its abort threshold")

    def timing_limits(self, plan_speed_m_s: float) -> tuple[float, float]:
        """(warn, abort) of the timing error (vehicle s) for a plan whose top speed is
        ``plan_speed_m_s``: those given, else the tracking thresholds over that speed,
        within ``TIMING_RANGE_S``."""
        lo, hi = TIMING_RANGE_S
        v = max(plan_speed_m_s, 1e-6)
        warn = self.timing_warn_s if self.timing_warn_s is not None else \
            min(hi, max(lo, self.tracking_warn_m / v))
        abort = self.timing_abort_s if self.timing_abort_s is not None else \
            min(hi, max(lo, self.tracking_abort_m / v))
        return min(warn, abort), abort


@dataclass
class _Figure:
    """One watched figure: its worst value, and since when it has been past abort."""

    name: str
    unit: str
    warn: float
    abort: float
    worst: float = 0.0
    worst_at_s: float | None = None
    worst_detail: str = ""          # what made the worst value (a late setpoint, ...)
    warnings: int = 0
    over_since_s: float | None = None
    over_since_wall: float | None = None
    #: wall seconds spent past ``warn`` in all (each sample standing for the wall time
    #: since the one before): what the start-up check judges a window by
    past_warn_wall_s: float = 0.0
    #: (wall s, wall s past abort since the sample before) over ``DUTY_WINDOW_WALL_S``
    _recent: deque = field(default_factory=deque)
    _over_wall: float = 0.0
    _last_report_wall: float = -math.inf
    _pending: float = 0.0          # worst value past warn since the last report
    _pending_detail: str = ""

    def sample(self, value: float, t_s: float, wall_s: float, detail: str = "") -> None:
        if value > self.worst:
            self.worst, self.worst_at_s, self.worst_detail = value, t_s, detail
        if value > self.warn and value > self._pending:
            self._pending, self._pending_detail = value, detail
        over = value > self.abort
        if over:
            if self.over_since_s is None:
                self.over_since_s, self.over_since_wall = t_s, wall_s
        else:
            self.over_since_s = self.over_since_wall = None
        # Each sample stands for the wall time since the one before; the window keeps the
        # sum of those past abort as it goes (samples come at up to a few hundred a second).
        recent = self._recent
        dt = min(wall_s - recent[-1][0], DUTY_WINDOW_WALL_S) if recent else 0.0
        if value > self.warn:
            self.past_warn_wall_s += dt
        dt_over = dt if over else 0.0
        recent.append((wall_s, dt_over))
        self._over_wall += dt_over
        while recent[0][0] < wall_s - DUTY_WINDOW_WALL_S:
            self._over_wall -= recent.popleft()[1]

    def restart(self) -> None:
        """No samples for a while, on purpose: the next one does not stand for the time
        since the last, nor continue its stretch past abort."""
        self._recent.clear()
        self._over_wall = 0.0
        self.over_since_s = self.over_since_wall = None

    def duty(self) -> float:
        """The share of the last ``DUTY_WINDOW_WALL_S`` of wall time spent past abort; 0
        until the window is (nearly) full."""
        recent = self._recent
        if len(recent) < 2:
            return 0.0
        span = recent[-1][0] - recent[0][0]
        return min(1.0, self._over_wall / span) if span >= 0.9 * DUTY_WINDOW_WALL_S else 0.0

    def report(self, now_wall: float, every_s: float) -> str | None:
        """A warning line for the worst value past warn since the last one, if due."""
        if self._pending <= 0.0 or now_wall - self._last_report_wall < every_s:
            return None
        line = (f"{self.name} {self._pending:.3g} {self.unit} past the warning threshold "
                f"{self.warn:g} {self.unit}" + (f" ({self._pending_detail})"
                                                 if self._pending_detail else ""))
        self.warnings += 1
        self._pending, self._pending_detail = 0.0, ""
        self._last_report_wall = now_wall
        return line


@dataclass
class FlightMonitor:
    """The live checks of one flight; fed by ``bridge.flight.Flight``."""

    limits: MonitorLimits = field(default_factory=MonitorLimits)
    #: the plan's top speed (m/s), from which the timing thresholds are derived
    plan_speed_m_s: float = 1.0
    #: the speed-up the vehicle announced (``bridge.startup_pace.sitl_speed_factor``), None
    #: when it says none
    announced_speedup: float | None = None
    #: the wall clock (monotonic s): ``time.monotonic``, or a test's own
    wall: Callable[[], float] = time.monotonic

    def __post_init__(self) -> None:
        lim = self.limits
        self.tracking = _Figure("tracking error", "m", lim.tracking_warn_m,
                                lim.tracking_abort_m)
        self.timing = _Figure("timing error", "s", *lim.timing_limits(self.plan_speed_m_s))
        self.backlog = _Figure("telemetry backlog", "s", lim.backlog_warn_s,
                               lim.backlog_abort_s)
        self.vehicle_warnings = 0
        self._vehicle_last_report = -math.inf
        self._last_setpoint_s: float | None = None
        self._gap_late_s = 0.0
        #: the last tracking sample, (vehicle s, m): what the live view's figures show
        self.last_tracking: tuple[float, float] | None = None

    # -- inputs ---------------------------------------------------------------------------

    def setpoint_sent(self, t_vehicle_s: float, period_s: float) -> None:
        """A setpoint went out at ``t_vehicle_s``: a gap beyond one period is late."""
        last = self._last_setpoint_s
        self._last_setpoint_s = t_vehicle_s
        if last is not None:
            late = t_vehicle_s - last - period_s
            if late > self._gap_late_s:
                self._gap_late_s = late

    def stream_paused(self) -> None:
        """The stream stops on purpose (a command wait): the next gap is not late."""
        self._last_setpoint_s = None

    def tracking_resumed(self) -> None:
        """The tracking check was off on purpose (a pause) and starts again."""
        self.tracking.restart()

    def link_timing(self, t_vehicle_s: float, backlog_wall_s: float, clock_lead_s: float,
                    rate: float) -> None:
        """One sample of timing (the clock lead, vehicle s, and the worst setpoint gap
        since the last sample) and of the backlog (the link's worst, wall s)."""
        gap, self._gap_late_s = self._gap_late_s, 0.0
        wall = self.wall()
        if clock_lead_s >= gap:
            self.timing.sample(clock_lead_s, t_vehicle_s, wall,
                               "the clock estimate ran ahead of the vehicle's stamps")
        else:
            self.timing.sample(gap, t_vehicle_s, wall, "a setpoint came late")
        self.backlog.sample(backlog_wall_s * rate, t_vehicle_s, wall,
                            f"telemetry waited {1000 * backlog_wall_s:.0f} ms of wall time "
                            "in the bridge")

    def tracking_error(self, t_vehicle_s: float, error_m: float, t_plan_s: float) -> None:
        """The estimate at ``t_vehicle_s`` stood ``error_m`` from the plan at ``t_plan_s``."""
        self.last_tracking = (t_vehicle_s, error_m)
        self.tracking.sample(error_m, t_vehicle_s, self.wall(), f"plan time {t_plan_s:.1f} s")

    def vehicle_pace(self, rate: float, load: float | None) -> str | None:
        """A warning when the vehicle runs slower than announced or at full load."""
        lim, parts = self.limits, []
        if self.announced_speedup and rate < lim.vehicle_rate_warn * self.announced_speedup:
            parts.append(f"the vehicle's clock runs at {rate:.1f}x of the "
                         f"{self.announced_speedup:g}x it announced")
        if load is not None and load > lim.vehicle_load_warn:
            parts.append(f"the vehicle's loop is {100 * load:.0f} % busy")
        now = self.wall()
        if not parts or now - self._vehicle_last_report < lim.report_every_s:
            return None
        self._vehicle_last_report = now
        self.vehicle_warnings += 1
        return "; ".join(parts) + ": it cannot keep its speed-up on this machine"

    # -- verdicts -------------------------------------------------------------------------

    def warnings_due(self) -> list[str]:
        now = self.wall()
        every = self.limits.report_every_s
        return [line for line in (fig.report(now, every) for fig in self.figures) if line]

    @property
    def figures(self) -> tuple[_Figure, ...]:
        return (self.timing, self.backlog, self.tracking)

    def abort_reason(self, t_vehicle_s: float) -> str | None:
        """Why the flight must end now, or None."""
        lim = self.limits
        sustain, now = lim.sustain_s, self.wall()
        for fig in self.figures:
            why = None
            if fig.over_since_s is not None and t_vehicle_s - fig.over_since_s >= sustain \
                    and now - fig.over_since_wall >= lim.sustain_wall_s:
                why = f"for {t_vehicle_s - fig.over_since_s:.1f} s of vehicle time"
            elif fig.duty() >= DUTY_ABORT:
                why = (f"for {100 * fig.duty():.0f} % of the last {DUTY_WINDOW_WALL_S:g} s "
                       f"of wall time, in bouts")
            if why:
                return (f"{fig.name} past {fig.abort:g} {fig.unit} {why} (worst "
                        f"{fig.worst:.3g} {fig.unit}): the flight cannot be flown correctly"
                        + ("" if fig is self.tracking else
                           "; this machine is too slow for the vehicle's speed-up"))
        return None

    @property
    def warnings(self) -> int:
        return sum(fig.warnings for fig in self.figures) + self.vehicle_warnings

    def summary(self) -> dict:
        return {"tracking_worst_m": self.tracking.worst,
                "tracking_warnings": self.tracking.warnings,
                "timing_worst_s": self.timing.worst,
                "timing_warnings": self.timing.warnings,
                "backlog_worst_s": self.backlog.worst,
                "backlog_warnings": self.backlog.warnings,
                "vehicle_pace_warnings": self.vehicle_warnings,
                "warnings": self.warnings}
