"""The exit status of ``mintime fly`` and ``mintime demo``: one named code per way a
flight ends, so scripts and CI can tell a refusal from a lost link from a broken flight.
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """What a flight session's process exits with."""

    #: the plan was flown, the vehicle held, landed and disarmed (or held, with --no-land)
    OK = 0
    #: an error no other code names
    FAILED = 1
    #: refused before flying: bad input, a plan the vehicle cannot fly, a command refused
    REFUSED = 2
    #: the vehicle left OFFBOARD (a failsafe, a pilot or a ground station took over)
    LEFT_OFFBOARD = 3
    #: no vehicle on the link, or its heartbeat was lost
    VEHICLE_LOST = 4
    #: a command was never acknowledged
    COMMAND_TIMEOUT = 5
    #: the vehicle did not reach a state in time (start pose, HOLD, touchdown)
    WAIT_TIMEOUT = 6
    #: the flight could not be flown correctly: tracking or timing past the abort limits
    #: (``bridge.flight_monitor``), the vehicle left in HOLD; or the start-up check found
    #: that this machine cannot hold the vehicle's speed-up
    DEGRADED = 7
    #: the vehicle's mission changed while its plan was flown (``--vehicle-mission``):
    #: the vehicle is left in HOLD
    MISSION_CHANGED = 8
    #: Ctrl-C: the vehicle is left in HOLD (or LAND with --on-interrupt land)
    INTERRUPTED = 130


def describe() -> str:
    """One line per code, for ``--help``."""
    return "; ".join(f"{int(c)} {c.name.lower().replace('_', ' ')}" for c in ExitCode)
