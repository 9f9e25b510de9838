"""Bounds of the point-mass model: Eq. 12 and Table I of the paper, as data with units.

Inside the planner angles are radians; mission files give them in degrees. Names carry
their units (``pitch_max_rad``, ``accel_max_m_s2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


@dataclass(frozen=True)
class Limits:
    """Symmetric bounds on pitch, pitch rate, heading rate and acceleration; a speed band.

    Attributes (Table I defaults):
        pitch_max_rad: |θ| ≤ θmax (Eq. 12d), 15 deg.
        speed_min_m_s, speed_max_m_s: V_min ≤ V ≤ V_max (Eq. 12e, 25), 0.001 .. 0.2 m/s.
        pitch_rate_max_rad_s: |θ̇| = |u1| ≤ U1max (Eq. 12a), 5 deg/s.
        heading_rate_max_rad_s: |ψ̇| = |u2| ≤ U2max (Eq. 12b), 10 deg/s.
        accel_max_m_s2: |V̇| = |u3| ≤ U3max (Eq. 12c), 0.01 m/s².
    """

    pitch_max_rad: float = math.radians(15.0)
    speed_min_m_s: float = 0.001
    speed_max_m_s: float = 0.2
    pitch_rate_max_rad_s: float = math.radians(5.0)
    heading_rate_max_rad_s: float = math.radians(10.0)
    accel_max_m_s2: float = 0.01

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"limit {f.name} must be a finite number, got {value!r}")
        for name in ("pitch_max_rad", "pitch_rate_max_rad_s", "heading_rate_max_rad_s",
                     "accel_max_m_s2", "speed_max_m_s"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"limit {name} must be > 0, got {getattr(self, name)!r}")
        if self.pitch_max_rad >= math.pi / 2:
            raise ValueError("limit pitch_max must be below 90 deg")
        if not 0.0 <= self.speed_min_m_s < self.speed_max_m_s:
            raise ValueError(
                f"limits need 0 <= speed_min < speed_max, got {self.speed_min_m_s} and "
                f"{self.speed_max_m_s} m/s")

    # Mission-file keys (the paper's units) and how they map onto the fields.
    FILE_KEYS = {
        "pitch_max_deg": ("pitch_max_rad", math.radians),
        "speed_min_m_s": ("speed_min_m_s", float),
        "speed_max_m_s": ("speed_max_m_s", float),
        "pitch_rate_max_deg_s": ("pitch_rate_max_rad_s", math.radians),
        "heading_rate_max_deg_s": ("heading_rate_max_rad_s", math.radians),
        "accel_max_m_s2": ("accel_max_m_s2", float),
    }

    def to_file_units(self) -> dict[str, float]:
        """The limits as mission-file keys (degrees, m/s, m/s²)."""
        out = {}
        for key, (field_name, conv) in self.FILE_KEYS.items():
            value = getattr(self, field_name)
            out[key] = math.degrees(value) if conv is math.radians else value
        return out


TABLE_I = Limits()
"""The paper's Table I."""


SMALL_QUADROTOR = Limits(pitch_max_rad=math.radians(15.0), speed_min_m_s=0.001,
                         speed_max_m_s=3.0, pitch_rate_max_rad_s=math.radians(30.0),
                         heading_rate_max_rad_s=math.radians(60.0), accel_max_m_s2=2.0)
"""A small real quadrotor (``planner/missions/fast_2d.toml``'s limits): what a
waypoint mission from a ground station is planned with unless told otherwise (Table I's
0.2 m/s would turn a pilot's mission into a crawl)."""
