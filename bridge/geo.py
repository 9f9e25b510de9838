"""Global positions (SIM_STATE, GLOBAL_POSITION_INT) to the vehicle's local NED frame
around its home (HOME_POSITION), as PX4 maps them.

PX4's ``MapProjection`` (``lib/geo``): the azimuthal equidistant projection on a sphere
of radius ``EARTH_RADIUS_M`` (PX4's ``CONSTANTS_RADIUS_OF_EARTH``) about home: a point's
distance and bearing from home are kept exactly. With c the central angle from home,

    x (north) = k · (cos φ0 sin φ − sin φ0 cos φ cos Δλ) · R
    y (east)  = k · cos φ sin Δλ · R,        k = c / sin c.

(The bridge shares no code with the simulator, whose ``sim/mavlink/geo.py`` holds the
same projection: they meet only on the wire.)
"""

from __future__ import annotations

import math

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
