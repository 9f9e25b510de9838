"""Leaving the plan in flight and coming back to it, with replanning (``--replan``): a
pilot's pause, and a mission changed on the vehicle while its plan is flown.

A pause: the vehicle put in HOLD while the plan is flown. The stream goes on with where
the vehicle holds (at rest) until it is switched back to OFFBOARD; then the rest of the
mission is replanned from where it is (``InFlightReplanner.resume``) and the plan goes
on. Any other mode, or a pause longer than ``ReplanConfig.pause_timeout_s``, ends the
flight as leaving OFFBOARD does; a rest that cannot be replanned ends it in HOLD.

A changed mission (``--vehicle-mission``): HOLD where the vehicle is, wait for it to
stop, and plan the new mission from there on the vehicle's own data (fence check
included, ``ReplanConfig.reprepare``); the flight then flies it from that point (into
OFFBOARD again: ``bridge.offboard_entry``). A new mission that cannot be planned or
flown from there leaves the vehicle in HOLD and ends the flight (exit 8): a broken plan
is never flown.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from bridge.exit_codes import ExitCode
from bridge.flight_errors import FlightDegraded, FlightError
from bridge.link_errors import LinkError
from bridge.px4_modes import HOLD, OFFBOARD
from bridge.setpoint_stream import at_rest

#: before the new mission is planned, the vehicle in HOLD slows below this horizontal
#: speed (m/s), within this many vehicle seconds
STOPPED_M_S = 0.25
STOP_TIMEOUT_S = 30.0


def where_it_is(pose, state, offset_ne):
    """``pose`` (at rest) moved to the vehicle's estimated position, in plan frame
    (plan position + ``offset_ne`` = vehicle local NED)."""
    if state.pos_ned_m is None:
        return pose
    p = np.asarray(state.pos_ned_m) - np.array([*offset_ne, 0.0])
    return dataclasses.replace(pose, pos_m=p * np.array([1.0, 1.0, -1.0]))


def pause(stream, reference, replanner, t0_plan: float, timeout_s: float, say) -> None:
    """The vehicle is in HOLD while the plan is flown (module docstring): stream where it
    holds until it is back in OFFBOARD, then splice in the rest of the mission replanned
    from there. ``reference``: the ``SplicedReference`` being flown; ``t0_plan``: the
    vehicle time the plan started. FlightError (LEFT_OFFBOARD, WAIT_TIMEOUT), or
    FlightDegraded when the rest cannot be replanned."""
    link = stream.link
    now = link.clock.now()
    version = reference.current
    t_plan = now - version.t0_s
    stream.phase = "paused (HOLD)"
    say(f"paused: the vehicle was switched to {link.state.mode_name} "
        f"{now - t0_plan:.1f} s into the plan; streaming where it holds until it is back "
        "in OFFBOARD, then the rest of the mission is replanned from there", "warning")
    pose = at_rest(reference.sample_at(now))

    def hold_pose():
        return where_it_is(pose, link.state, stream.offset_ne)

    def back() -> bool:
        mode = link.state.custom_mode
        if mode not in (HOLD, OFFBOARD):
            stream.check_offboard()   # raises: another mode took the vehicle
        return mode == OFFBOARD

    stream.hold(hold_pose, back, timeout_s, "the vehicle to be switched back to OFFBOARD",
                watch_offboard=False)
    stream.phase = "replanning after the pause"
    pose = hold_pose()
    r = replanner.resume(t_plan, link.state, link.clock.now,
                         lambda done: stream.hold(pose, done, 30.0,
                                                  "the replan after the pause"))
    if not r.success:
        raise FlightDegraded(f"the rest of the mission could not be replanned from where "
                             f"the vehicle is after the pause: {r.reason}")
    stream.phase = "the plan"
    say(f"resumed: the rest of the mission replanned from where the vehicle is, "
        f"{r.remaining_after_s:.1f} s (it had {r.remaining_before_s:.1f} s left when "
        "paused)")


def hold_for_new_mission(stream, reference, reprepare, reason: str, say):
    """The vehicle's mission changed (``reason``) while ``reference`` was flown: HOLD
    where the vehicle is, wait for it to stop, and plan the new mission from there
    (``reprepare()``: a ``PreparedPlan``). FlightError (MISSION_CHANGED) when it cannot
    be planned or flown from there; the vehicle holds."""
    from bridge.vehicle_mission import MissionRefused

    link = stream.link
    say(f"{reason}: holding, and planning the new mission from where the vehicle is",
        "warning")
    stream.phase = "hold (the mission changed)"
    st = link.state
    stream.hold_mode(where_it_is(at_rest(reference.sample_at(link.clock.now())), st,
                                 stream.offset_ne))
    try:
        link.wait_for(lambda: st.vel_ned_m_s is not None and
                      math.hypot(*st.vel_ned_m_s) < STOPPED_M_S,
                      STOP_TIMEOUT_S / max(link.clock.rate, 1e-3) + 5.0,
                      "the vehicle to stop in HOLD")
        return reprepare()
    except MissionRefused as exc:
        raise FlightError(f"{reason}; the new mission cannot be flown from here: {exc};"
                          " the vehicle holds", ExitCode.MISSION_CHANGED) from None
    except LinkError as exc:
        raise FlightError(f"{reason}; {exc}; the vehicle holds",
                          ExitCode.MISSION_CHANGED) from None
