"""Flat-earth conversion between local NED (m) and latitude/longitude/altitude.

Around a home point (PX4 SITL's default: 47.397742 N, 8.545594 E, 488 m AMSL) the
local tangent plane is accurate to millimetres over the few hundred metres a mission
covers (equirectangular projection on the WGS-84 mean radius).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_371_008.8


@dataclass(frozen=True)
class Home:
    """Home: origin of the local frame. Degrees and metres AMSL."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def to_global(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m AMSL) of a local NED point."""
        lat = self.lat_deg + math.degrees(n / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(
            self.lat_deg))))
        return lat, lon, self.alt_m - d

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Local NED (m) of a global point; the inverse of ``to_global``."""
        n = math.radians(lat_deg - self.lat_deg) * EARTH_RADIUS_M
        e = math.radians(lon_deg - self.lon_deg) * EARTH_RADIUS_M * math.cos(
            math.radians(self.lat_deg))
        return n, e, self.alt_m - alt_m
