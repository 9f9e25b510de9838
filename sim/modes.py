"""Flight modes as PX4 names them, with their MAVLink ``custom_mode`` encodings.

``custom_mode = main_mode << 16 | sub_mode << 24`` (PX4's ``px4_custom_mode`` union).
Only the modes this vehicle flies are listed; the MAVLink layer maps DO_SET_MODE
(main, sub) pairs through ``MODE_BY_PX4``.
"""

from __future__ import annotations

from enum import Enum


class FlightMode(Enum):
    """(PX4 name, main mode, sub mode)."""

    HOLD = ("AUTO.LOITER", 4, 3)
    TAKEOFF = ("AUTO.TAKEOFF", 4, 2)
    LAND = ("AUTO.LAND", 4, 6)
    MISSION = ("AUTO.MISSION", 4, 4)
    RTL = ("AUTO.RTL", 4, 5)
    OFFBOARD = ("OFFBOARD", 6, 0)
    POSCTL = ("POSCTL", 3, 0)

    @property
    def px4_name(self) -> str:
        return self.value[0]

    @property
    def main_mode(self) -> int:
        return self.value[1]

    @property
    def sub_mode(self) -> int:
        return self.value[2]

    @property
    def custom_mode(self) -> int:
        return (self.main_mode << 16) | (self.sub_mode << 24)


MODE_BY_PX4 = {(m.main_mode, m.sub_mode): m for m in FlightMode}
