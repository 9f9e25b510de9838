"""Flat-earth conversion of global positions (SIM_STATE, GLOBAL_POSITION_INT) to the
vehicle's local NED frame around its home (HOME_POSITION).

Equirectangular projection on the WGS-84 mean radius, the convention PX4's SITL and
``mintime sim`` use for their local frames; millimetre-accurate over a mission's extent.
(The bridge shares no code with the simulator: they meet only on the wire.)
"""

from __future__ import annotations

import math

EARTH_RADIUS_M = 6_371_008.8


def global_to_ned(lat_deg: float, lon_deg: float, alt_m: float, home_lat_deg: float,
                  home_lon_deg: float, home_alt_m: float) -> tuple[float, float, float]:
    """Local NED (m) of a global point (deg, deg, m AMSL) around home."""
    n = math.radians(lat_deg - home_lat_deg) * EARTH_RADIUS_M
    e = math.radians(lon_deg - home_lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(
        home_lat_deg))
    return n, e, home_alt_m - alt_m
