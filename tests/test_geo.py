"""The one geodesy of both sides (``planner.geodetic``) is PX4's MapProjection: the
azimuthal equidistant projection on a sphere of 6,371,000 m about home. Checked here
against what defines that projection, computed independently: a point's local (N, E)
has the great-circle (haversine) distance from home as its length and the initial
bearing from home as its direction; the inverse undoes the forward map; ``Home`` (what
the vehicle maps with) is the same map as the functions.
"""

from __future__ import annotations

import math

import pytest

from planner.geodetic import Home, global_to_ned, ned_to_global

R = 6_371_000.0
HOME = Home()   # PX4 SITL's default home, 47.397742 N, 8.545594 E


def _destination(lat0: float, lon0: float, bearing: float, dist: float) -> tuple[float, float]:
    """The point ``dist`` metres from (lat0, lon0) along the great circle at ``bearing``."""
    p0, l0, d = math.radians(lat0), math.radians(lon0), dist / R
    p = math.asin(math.sin(p0) * math.cos(d) + math.cos(p0) * math.sin(d) * math.cos(bearing))
    lon = l0 + math.atan2(math.sin(bearing) * math.sin(d) * math.cos(p0),
                          math.cos(d) - math.sin(p0) * math.sin(p))
    return math.degrees(p), math.degrees(lon)


def _haversine(lat0, lon0, lat, lon) -> float:
    p0, p = math.radians(lat0), math.radians(lat)
    a = math.sin((p - p0) / 2) ** 2 + math.cos(p0) * math.cos(p) * math.sin(
        math.radians(lon - lon0) / 2) ** 2
    return 2 * R * math.asin(math.sqrt(a))


@pytest.mark.parametrize("dist_m", [10.0, 1_000.0, 10_000.0])
@pytest.mark.parametrize("bearing_deg", [0.0, 37.0, 90.0, 200.0, 300.0])
def test_distance_and_bearing_from_home_are_kept(dist_m, bearing_deg):
    lat, lon = _destination(HOME.lat_deg, HOME.lon_deg, math.radians(bearing_deg), dist_m)
    n, e, d = global_to_ned(lat, lon, HOME.alt_m - 3.0, HOME.lat_deg, HOME.lon_deg,
                            HOME.alt_m)
    assert math.hypot(n, e) == pytest.approx(_haversine(HOME.lat_deg, HOME.lon_deg, lat, lon),
                                             abs=1e-6)
    assert math.hypot(n, e) == pytest.approx(dist_m, abs=1e-6)
    assert math.degrees(math.atan2(e, n)) % 360.0 == pytest.approx(bearing_deg, abs=1e-7)
    assert d == pytest.approx(3.0)
    # ``Home``'s methods: the same forward map, and an inverse that undoes it
    assert HOME.to_local(lat, lon, HOME.alt_m - 3.0) == pytest.approx((n, e, d), abs=1e-9)
    back = HOME.to_global(n, e, d)
    assert back[0] == pytest.approx(lat, abs=1e-12) and back[1] == pytest.approx(lon, abs=1e-12)


def test_it_is_not_the_flat_earth_formula():
    """The equirectangular map (on 6,371,008.8 m) is centimetres off at 500 m north-east,
    where the meridians converge: enough to tell the two apart."""
    lat, lon = _destination(HOME.lat_deg, HOME.lon_deg, math.radians(45.0), 500.0)
    n, e, _ = global_to_ned(lat, lon, 0.0, HOME.lat_deg, HOME.lon_deg, 0.0)
    r_old = 6_371_008.8
    n_old = math.radians(lat - HOME.lat_deg) * r_old
    e_old = math.radians(lon - HOME.lon_deg) * r_old * math.cos(math.radians(HOME.lat_deg))
    assert 0.01 < math.hypot(n - n_old, e - e_old) < 0.1
    assert HOME.to_local(HOME.lat_deg, HOME.lon_deg, HOME.alt_m) == (0.0, 0.0, 0.0)


def test_home_is_px4_sitls_default_and_a_value():
    assert (HOME.lat_deg, HOME.lon_deg, HOME.alt_m) == (47.397742, 8.545594, 488.0)
    assert Home(47.0, 8.0, 400.0) == Home(47.0, 8.0, 400.0)
    with pytest.raises(AttributeError):
        HOME.alt_m = 0.0   # frozen: a server's home cannot move under its telemetry


def test_the_inverse_undoes_the_forward_map_and_is_homes():
    """``ned_to_global`` is the inverse of ``global_to_ned`` and is ``Home.to_global``."""
    for n, e, d in [(0.0, 0.0, -2.5), (120.0, -35.0, -10.0), (-4000.0, 2500.0, 3.0)]:
        lat, lon, alt = ned_to_global(n, e, d, HOME.lat_deg, HOME.lon_deg, HOME.alt_m)
        assert (lat, lon, alt) == pytest.approx(HOME.to_global(n, e, d), abs=1e-12)
        back = global_to_ned(lat, lon, alt, HOME.lat_deg, HOME.lon_deg, HOME.alt_m)
        assert back == pytest.approx((n, e, d), abs=1e-6)
