"""What ends a flight early, as the flight's phases raise it (``bridge.flight.Flight``).

``FlightError`` ends the flight where it is, with the exit status to use; a
``FlightDegraded`` (and ``MissionChanged``) is the flight's own verdict that it cannot go
on correctly, and ends it in HOLD first (``bridge.flight_endings.end_degraded``).
"""

from __future__ import annotations

from bridge.exit_codes import ExitCode


class FlightError(Exception):
    """The flight could not go on; ``code`` is the process exit status to use."""

    def __init__(self, message: str, code: int = ExitCode.FAILED) -> None:
        super().__init__(message)
        self.code = ExitCode(code)


class FlightDegraded(Exception):
    """The flight cannot be flown correctly (the monitor's verdict, a plan the vehicle
    cannot fly, a heading that does not settle): end it in HOLD, exit ``code``."""

    code = ExitCode.DEGRADED


class MissionChanged(FlightDegraded):
    """The vehicle's stored mission is not the one planned for: end in HOLD."""

    code = ExitCode.MISSION_CHANGED
