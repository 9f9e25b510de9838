"""How a flight ends: HOLD, then LAND (or RTL) to touchdown and disarm; HOLD where the
vehicle is when the flight cannot be flown correctly; HOLD (or LAND) on Ctrl-C.

HOLD is asked for with the end pose streamed until it is acknowledged, so that a HOLD
lost on the link does not leave the vehicle to its offboard-loss failsafe
(``SetpointStream.hold_mode``). The end pose is where the reference ends (the last plan
spliced in, with any blend still closing), so the stream does not step at the hand-over.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as m

from bridge.exit_codes import ExitCode
from bridge.flight_errors import FlightError
from bridge.link_errors import LinkError
from bridge.px4_modes import HOLD, set_mode_params
from bridge.setpoint_stream import at_rest


def hold_and_land(stream, end_sample, config, say) -> None:
    """HOLD at ``end_sample`` (at rest) for ``config.hold_s`` (vehicle s), then (with
    ``config.land``) RTL or LAND until the vehicle disarms. FlightError (WAIT_TIMEOUT)
    when HOLD or the touchdown does not come."""
    link, cfg = stream.link, config
    stream.phase = "hold"
    stream.hold_mode(at_rest(end_sample))
    t_hold = link.clock.now()
    try:
        link.wait_for(lambda: link.clock.now() - t_hold >= cfg.hold_s and
                      link.state.custom_mode == HOLD,
                      cfg.hold_s / max(link.clock.rate, 1e-3) + 10.0, "HOLD")
    except LinkError as exc:
        raise FlightError(str(exc), ExitCode.WAIT_TIMEOUT) from None
    if not cfg.land:
        return
    stream.phase = "landing"
    if cfg.return_to_launch:
        stream.command("RTL", m.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    else:
        stream.command("LAND", m.MAV_CMD_NAV_LAND)
    try:
        link.wait_for(lambda: not link.state.armed, cfg.land_timeout_s / max(
            link.clock.rate, 1e-3) + 10.0, "touchdown and disarm")
    except LinkError as exc:
        raise FlightError(f"{exc} ({link.state.describe()})", ExitCode.WAIT_TIMEOUT) \
            from None
    say("landed and disarmed")


def end_degraded(stream, reason: str, code: ExitCode, say) -> None:
    """The flight's own verdict (the monitor's abort, a changed mission, ...): HOLD where
    the vehicle is, then FlightError(``code``) with ``reason`` (and HOLD's failure)."""
    say(f"{reason}: ending the flight in HOLD", "error")
    stream.phase = "hold (flight degraded)"
    stream.link.interrupt = None
    try:
        stream.command("HOLD", m.MAV_CMD_DO_SET_MODE, *set_mode_params("LOITER"))
    except FlightError as exc:
        reason += f"; HOLD failed too: {exc}"
    raise FlightError(reason, code)


def interrupted(link, what: str, phase: str, say) -> None:
    """Ctrl-C during ``phase``: send ``what`` ("hold" or "land") and say so; a command
    that cannot be sent is said, not raised (the interrupt goes on)."""
    say(f"interrupted during {phase}: sending {what.upper()}", "warning")
    link.interrupt = None  # the HOLD/LAND command itself must be allowed to wait
    try:
        if what == "land":
            link.command(m.MAV_CMD_NAV_LAND)
        else:
            link.command(m.MAV_CMD_DO_SET_MODE, *set_mode_params("LOITER"))
    except LinkError as exc:
        say(f"could not send {what.upper()}: {exc}", "error")
