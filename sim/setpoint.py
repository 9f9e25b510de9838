"""Setpoints the autopilot tracks: any subset of what SET_POSITION_TARGET can express.

Fields left ``None`` are not used (a type_mask's "ignore" bits). NED, SI units, rad.
A setpoint whose *used* fields are not all finite is rejected as a whole and the last
valid one stays in force (PX4 behaviour); ``validate`` says why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Setpoint:
    """A position/velocity/acceleration/yaw target in NED.

    Attributes:
        pos_ned_m, vel_ned_m_s, acc_ned_m_s2: targets or None (not used).
        yaw_rad, yaw_rate_rad_s: heading target (not wrapped needed: errors are wrapped)
            and heading-rate feed-forward, or None.
    """

    pos_ned_m: Vec3 | None = None
    vel_ned_m_s: Vec3 | None = None
    acc_ned_m_s2: Vec3 | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None

    def validate(self) -> str | None:
        """None if usable, else the reason it is not."""
        used = 0
        for name in ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2"):
            value = getattr(self, name)
            if value is None:
                continue
            used += 1
            if len(value) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v)
                                          for v in value):
                return f"{name} has a non-finite or missing component: {value!r}"
        for name in ("yaw_rad", "yaw_rate_rad_s"):
            value = getattr(self, name)
            if value is None:
                continue
            used += 1
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                return f"{name} is not finite: {value!r}"
        if used == 0:
            return "no field is used (everything ignored)"
        return None
