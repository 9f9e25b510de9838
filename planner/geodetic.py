"""Geodetic positions (lat, lon, alt AMSL) to and from a local NED frame around a home,
as PX4 maps them: the one conversion of the vehicle (``sim``: its telemetry, the mission
items and global setpoints it receives) and of the companion (``bridge``, ``planner``:
mission items, QGroundControl files, SIM_STATE and GLOBAL_POSITION_INT telemetry), so
that both sides put a point at the same place.

PX4's ``MapProjection`` (``lib/geo``): the azimuthal equidistant projection on a sphere
of radius ``EARTH_RADIUS_M`` (PX4's ``CONSTANTS_RADIUS_OF_EARTH``) about home: a point's
distance and bearing from home are kept exactly. With c the central angle from home,

    x (north) = k · (cos φ0 sin φ − sin φ0 cos φ cos Δλ) · R
    y (east)  = k · cos φ sin Δλ · R,        k = c / sin c.

and back, with c = √(n² + e²) / R:

    φ = asin(cos c sin φ0 + n sin c cos φ0 / (R c)),
    λ = λ0 + atan2(e sin c, R c cos φ0 cos c − n sin φ0 sin c).

Degrees, metres and metres AMSL; NED with down positive (d = home altitude − altitude).
``Home`` is the same map as methods of the origin, PX4 SITL's default home by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_371_000.0


def global_to_ned(lat_deg: float, lon_deg: float, alt_m: float, home_lat_deg: float,
                  home_lon_deg: float, home_alt_m: float) -> tuple[float, float, float]:
    """Local NED (m) of a global point (deg, deg, m AMSL) around home."""
    lat, lat0 = math.radians(lat_deg), math.radians(home_lat_deg)
    d_lon = math.radians(lon_deg - home_lon_deg)
    sin_lat, cos_lat, sin_lat0, cos_lat0 = (math.sin(lat), math.cos(lat), math.sin(lat0),
                                            math.cos(lat0))
    cos_d_lon = math.cos(d_lon)
    c = math.acos(max(-1.0, min(1.0, sin_lat0 * sin_lat + cos_lat0 * cos_lat * cos_d_lon)))
    k = c / math.sin(c) if c > 1e-15 else 1.0
    n = k * (cos_lat0 * sin_lat - sin_lat0 * cos_lat * cos_d_lon) * EARTH_RADIUS_M
    e = k * cos_lat * math.sin(d_lon) * EARTH_RADIUS_M
    return n, e, home_alt_m - alt_m


def ned_to_global(n: float, e: float, d: float, home_lat_deg: float, home_lon_deg: float,
                  home_alt_m: float) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of a local NED point around home; the inverse of
    ``global_to_ned``."""
    lat0, lon0 = math.radians(home_lat_deg), math.radians(home_lon_deg)
    x, y = n / EARTH_RADIUS_M, e / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c < 1e-15:
        return home_lat_deg, home_lon_deg, home_alt_m - d
    sin_c, cos_c = math.sin(c), math.cos(c)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    lat = math.asin(cos_c * sin_lat0 + x * sin_c * cos_lat0 / c)
    lon = lon0 + math.atan2(y * sin_c, c * cos_lat0 * cos_c - x * sin_lat0 * sin_c)
    return math.degrees(lat), math.degrees(lon), home_alt_m - d


@dataclass(frozen=True)
class Home:
    """Home: the origin of the local frame, degrees and metres AMSL (by default PX4
    SITL's: 47.397742 N, 8.545594 E, 488 m)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def to_global(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m AMSL) of a local NED point (m): ``ned_to_global``."""
        return ned_to_global(n, e, d, self.lat_deg, self.lon_deg, self.alt_m)

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Local NED (m) of a global point; the inverse of ``to_global``:
        ``global_to_ned``."""
        return global_to_ned(lat_deg, lon_deg, alt_m, self.lat_deg, self.lon_deg, self.alt_m)
