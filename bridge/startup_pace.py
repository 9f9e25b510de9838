"""The start-up check: whether this machine holds the pace of the flight, measured over
the pre-arm stream, before anything is armed; and the speed factor a PX4 SITL runs at.

Over a paced link (UDP, the wall clock) the bridge streams setpoints for at least
``FlyConfig.startup_window_wall_s`` of wall time before arming, with telemetry in,
setpoints out and everything logged, as in flight. Over that window: the bridge's own
CPU share (of one core), the vehicle's clock rate against the speed-up it announced
(``sitl_speed_factor``), the monitor's timing and backlog, and the vehicle's own load
(SYS_STATUS). A shortfall refuses the flight (exit 7) naming what is short and a
speed-up that would hold (``StartupCheck.holdable_speedup``). In lockstep the vehicle
moves only while the bridge waits: there is no pace to measure.

A shortfall is what lasts: the bridge's load and the vehicle's clock rate are averages
over the window, and the timing and the backlog refuse when past their abort threshold
at all, or past their warning threshold for ``WARN_SHARE_MAX`` of the window's wall time.
A lone hiccup past the warning threshold (a shared machine's 40 ms pause of the vehicle
is 0.2 s of its clock at 5x) is said in the start-up line and warned of in flight, as
the monitor does (``bridge.flight_monitor``), but is not a pace this machine cannot hold.
"""

from __future__ import annotations

import math
import time

from bridge.exit_codes import ExitCode
from bridge.flight_errors import FlightError

#: PX4's defaults of the link-loss timeouts its SITL start-up script multiplies by
#: ``PX4_SIM_SPEED_FACTOR`` (``etc/init.d-posix/rcS``): COM_DL_LOSS_T, COM_OBC_LOSS_T (s)
_LOSS_T_DEFAULTS = (10.0, 5.0)
#: the share of the start-up window's wall time the timing or the backlog may spend past
#: its warning threshold (module docstring): a bridge descheduled 300 ms in every 400 ms
#: spends 75 %, one 40 ms pause of the vehicle in a 1 s window 2-6 %
WARN_SHARE_MAX = 0.2


def sitl_speed_factor(dl_loss_t: float | None, obc_loss_t: float | None) -> float | None:
    """The speed factor a PX4 SITL says it runs at, or None where it says nothing.

    PX4's SITL start-up script, given ``PX4_SIM_SPEED_FACTOR`` F, sets the GCS and the
    onboard-computer link-loss timeouts to F times their defaults (10 s, 5 s), the only
    place PX4 tells a client its factor; both scaled by the same F is that script's mark
    (a person who changed one is not taken for a simulator). At the defaults the vehicle
    runs at 1x (a real one too: its clock is then compared with the wall clock)."""
    if dl_loss_t is None or obc_loss_t is None:
        return None
    f_dl, f_obc = dl_loss_t / _LOSS_T_DEFAULTS[0], obc_loss_t / _LOSS_T_DEFAULTS[1]
    if f_dl <= 0 or abs(f_dl - f_obc) > 1e-3 * max(f_dl, f_obc):
        return None
    return round(f_dl, 3)


class StartupCheck:
    """The start-up check of one flight.

    Args:
        load_max: the share of one core the bridge may be busy (above it the check
            refuses), and of its loop the vehicle at the speed-up the check names.
        enforce: refuse a flight that is short (else only warn); the monitor's own
            abort during the window refuses it either way.
    """

    def __init__(self, load_max: float, enforce: bool = True) -> None:
        self.load_max = load_max
        self.enforce = enforce
        #: what the check measured (bridge load, vehicle load and clock rate, the worst
        #: timing and backlog, the holdable speed-up), or ``{"lockstep": True}``
        self.figures: dict = {}
        self._wall0 = self._cpu0 = 0.0
        self._past_warn0: tuple[float, float] = (0.0, 0.0)

    def begin(self, monitor) -> None:
        """The window starts (the pre-arm stream); ``monitor``: the flight's
        ``FlightMonitor``, whose timing and backlog the window is judged by."""
        self._wall0, self._cpu0 = time.monotonic(), time.process_time()
        self._past_warn0 = (monitor.timing.past_warn_wall_s, monitor.backlog.past_warn_wall_s)

    def judge(self, link, monitor, aborted: str | None, say) -> None:
        """The window is over: say the pace, or raise FlightError(DEGRADED) naming what
        is short and a speed-up that would hold. ``aborted``: the monitor's verdict if it
        ended the window early. ``say(text, level)``: the flight's event."""
        if not link.transport.paced:
            if aborted:
                raise FlightError(aborted, ExitCode.DEGRADED)
            self.figures = {"lockstep": True}
            return
        window = max(time.monotonic() - self._wall0, 1e-6)
        bridge_load = (time.process_time() - self._cpu0) / window
        announced = monitor.announced_speedup
        rate = link.clock.rate if link.clock.rate_fitted else None
        vehicle_load = link.state.load
        self.figures = {"bridge_load": bridge_load, "vehicle_load": vehicle_load,
                        "clock_rate": rate, "announced_speedup": announced,
                        "timing_worst_s": monitor.timing.worst,
                        "backlog_worst_s": monitor.backlog.worst}
        short = [aborted] if aborted else []
        limit = self.load_max
        if bridge_load > limit:
            short.append(f"the bridge needs {100 * bridge_load:.0f} % of a core (more than "
                         f"{100 * limit:.0f} %)")
        # The vehicle's pace is its clock against the speed-up it announced: its load
        # (SYS_STATUS) says why it falls behind, not whether (a simulator can report a
        # high load and still hold its clock).
        if announced and rate is not None and \
                rate < monitor.limits.vehicle_rate_warn * announced:
            short.append(f"the vehicle's clock runs at {rate:.1f}x of {announced:g}x"
                         + (f" (it reports {100 * vehicle_load:.0f} % load)"
                            if vehicle_load is not None else ""))
        hiccups = []
        for key, fig, before in (("timing", monitor.timing, self._past_warn0[0]),
                                 ("backlog", monitor.backlog, self._past_warn0[1])):
            share = min(1.0, (fig.past_warn_wall_s - before) / window)
            self.figures[f"{key}_past_warn_share"] = share
            if fig.worst <= fig.warn:
                continue
            line = (f"{fig.name} past {fig.warn:.3g} s for {100 * share:.0f} % of the "
                    f"window, worst {fig.worst:.3f} s (vehicle)"
                    + (f": {fig.worst_detail}" if fig.worst_detail else ""))
            lasting = fig.worst > fig.abort or share >= WARN_SHARE_MAX
            (short if lasting else hiccups).append(line)
        pace = (f"bridge {100 * bridge_load:.0f} % of a core"
                + (f", vehicle {100 * vehicle_load:.0f} % busy" if vehicle_load is not None
                   else "") + (f", vehicle clock {rate:.1f}x" if rate is not None else "")
                + "".join(f"; {h}" for h in hiccups))
        self.figures["holdable_speedup"] = holdable = self.holdable_speedup()
        if not short or (not self.enforce and not aborted):
            say(f"start-up check: {pace}" + (f" (would refuse: {'; '.join(short)})"
                                             if short else ""),
                "warning" if short or hiccups else "info")
            return
        hint = (f"; about {holdable:g}x would hold here" if holdable is not None else "")
        raise FlightError(f"start-up check: this machine cannot hold the pace of this flight "
                          f"({'; '.join(short)}){hint}", ExitCode.DEGRADED)

    def holdable_speedup(self) -> float | None:
        """The speed-up the figures say this machine holds with margin (each of the
        bridge and the vehicle at most ``load_max`` busy, the vehicle's clock at 90 % of
        what it was asked), or None for a real vehicle."""
        st, limit = self.figures, self.load_max
        announced = st["announced_speedup"]
        if not announced:
            return None
        scale = [limit / st["bridge_load"]] if st["bridge_load"] > 0 else []
        if st["vehicle_load"]:
            scale.append(limit / st["vehicle_load"])
        if st["clock_rate"] is not None:
            scale.append(0.9 * st["clock_rate"] / announced)
        if not scale:
            return None
        x = announced * min(scale)
        return max(0.5, math.floor(x) if x >= 2 else round(x, 1))
