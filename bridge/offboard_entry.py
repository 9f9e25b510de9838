"""Into OFFBOARD: the setpoint stream first, then (arming and) the mode switch, confirmed
by the vehicle's heartbeat. The one sequence for the start of a flight and for a new
mission flown from where the vehicle holds (``bridge.flight.Flight``).

PX4 takes OFFBOARD only with a live setpoint stream, and wants a fresh setpoint when the
switch is asked for (https://docs.px4.io/main/en/flight_modes/offboard.html): so the
start pose is streamed at rest for ``pre_stream`` first, and streamed on while the arm
and mode commands are awaited (``SetpointStream.holding``). The switch is done when the
heartbeat shows OFFBOARD, not when the command is acknowledged: the heartbeat's mode is
what the rest of the flight watches (a vehicle not in OFFBOARD ends it).
"""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as m

from bridge.px4_modes import OFFBOARD, set_mode_params

#: vehicle seconds for the heartbeat (1 Hz) to show OFFBOARD once the mode was accepted:
#: five heartbeats, so that the few a lossy link drops do not fail the switch
MODE_CONFIRM_S = 5.0


def pre_stream(stream, start, duration_s: float, what: str,
               wall_window_s: float | None = None) -> None:
    """Stream ``start`` (at rest) for ``duration_s`` vehicle seconds and, with
    ``wall_window_s``, at least that many wall seconds (the start-up check's window:
    ``bridge.startup_pace``). FlightError (WAIT_TIMEOUT) after ``duration_s`` + 5 s of
    vehicle time, and with a wall window not before it + 5 s of the link's clock: at a
    speed-up, a clock rate not fitted yet would otherwise leave the window too little
    wall time."""
    link = stream.link
    t0, wall0 = link.clock.now(), time.monotonic()
    window = wall_window_s or 0.0
    stream.hold(start, lambda: link.clock.now() - t0 >= duration_s
                and time.monotonic() - wall0 >= window,
                duration_s + 5.0, what, watch_offboard=False,
                min_wall_s=window + 5.0 if wall_window_s is not None else 0.0)


def enter_offboard(stream, start, arm: bool = False) -> None:
    """(Arm, then) switch to OFFBOARD with ``start`` streamed, and wait for the
    heartbeat to show it (``MODE_CONFIRM_S``). FlightError on a command refused or not
    acknowledged, or no OFFBOARD in the heartbeat. Follows ``pre_stream``."""
    link = stream.link
    stream.holding = start   # streamed while the commands are awaited
    if arm:
        stream.command("arm", m.MAV_CMD_COMPONENT_ARM_DISARM, 1,
                       done=lambda: link.state.armed)
    stream.send(start, link.clock.now())   # the fresh setpoint PX4 asks for
    stream.command("OFFBOARD", m.MAV_CMD_DO_SET_MODE, *set_mode_params("OFFBOARD"),
                   done=lambda: link.state.custom_mode == OFFBOARD)
    stream.phase = "switching to OFFBOARD"
    stream.hold(start, lambda: link.state.custom_mode == OFFBOARD, MODE_CONFIRM_S,
                "the heartbeat to show OFFBOARD", watch_offboard=False)
    stream.holding = None
