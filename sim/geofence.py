"""The vehicle's geofence: where it may fly, and when a breach begins.

The allowed region, as PX4's navigator defines it (``Geofence::checkPolygons``):

- inside at least one *inclusion* area (polygon or circle), if any inclusion area is
  uploaded — several inclusion areas are a union, not an intersection;
- outside every *exclusion* area;
- within ``GF_MAX_HOR_DIST`` metres of home horizontally and ``GF_MAX_VER_DIST`` metres
  above home (each 0 = off).

Areas are in local NED (north, east), metres, as ``sim.mission_items`` keeps them; home
is where the vehicle armed (PX4 sets home at arming). A point exactly on a boundary
counts as inside (even-odd ray casting, edges half-open as usual: which side a point
exactly on an edge falls is not promised).

:func:`margin_m` is the signed horizontal distance to the nearest boundary of that
region (positive inside): what a planner can check a sampled path against, with its own
margin, so that the vehicle will not see a breach. The companion's planner reads the
same semantics (``planner/fence.py``); this docstring is the reference.

:class:`Geofence` is the monitor the vehicle runs: polled at every control tick while
armed, it checks at ``CHECK_RATE_HZ`` of simulation time on the estimate (PX4 checks in
its navigator loop, on the estimated global position), in every mode, unless
``GF_ACTION`` is 0 or there is nothing to check; a breach is reported once, when it
begins (a new breach needs the vehicle back inside first). What the vehicle does about
it (``GF_ACTION``: a mode change, the failsafe flag, where to hold) is its mode logic
(``sim.vehicle``), as in PX4 the commander's failsafe acts on the navigator's
``geofence_result``.
"""

from __future__ import annotations

import math
from enum import IntEnum

from sim.mission_items import FenceAreas

CHECK_RATE_HZ = 10.0   # geofence checks per second of simulation time
_CHECK_PERIOD_S = 1.0 / CHECK_RATE_HZ


class GeofenceAction(IntEnum):
    """``GF_ACTION`` values, as PX4 numbers them."""

    NONE = 0
    WARNING = 1
    HOLD = 2
    RTL = 3
    TERMINATE = 4   # not simulated: the vehicle lands instead (``sim.vehicle``)
    LAND = 5


def point_in_polygon(n: float, e: float, vertices: tuple[tuple[float, float], ...]) -> bool:
    """Even-odd rule: is (n, e) inside the polygon ``vertices`` ((north, east), m)?

    The polygon is closed implicitly (last vertex back to the first); fewer than three
    vertices enclose nothing.
    """
    inside = False
    count = len(vertices)
    if count < 3:
        return False
    n1, e1 = vertices[-1]
    for n2, e2 in vertices:
        # Does the edge cross the ray from (n, e) toward +east at this north?
        if (n1 > n) != (n2 > n):
            e_cross = e1 + (n - n1) * (e2 - e1) / (n2 - n1)
            if e < e_cross:
                inside = not inside
        n1, e1 = n2, e2
    return inside


def point_in_circle(n: float, e: float, center_ne_m: tuple[float, float],
                    radius_m: float) -> bool:
    """Is (n, e) within ``radius_m`` of the centre (boundary included)?"""
    return math.hypot(n - center_ne_m[0], e - center_ne_m[1]) <= radius_m


def distance_to_polygon_edge(n: float, e: float,
                             vertices: tuple[tuple[float, float], ...]) -> float:
    """Distance (m) from (n, e) to the nearest edge of the closed polygon."""
    best = math.inf
    n1, e1 = vertices[-1]
    for n2, e2 in vertices:
        dn, de = n2 - n1, e2 - e1
        length2 = dn * dn + de * de
        t = 0.0 if length2 == 0.0 else ((n - n1) * dn + (e - e1) * de) / length2
        t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
        d = math.hypot(n - (n1 + t * dn), e - (e1 + t * de))
        if d < best:
            best = d
        n1, e1 = n2, e2
    return best


def _signed_polygon(n: float, e: float, vertices) -> float:
    """Signed distance to the polygon's boundary, m: positive inside."""
    if len(vertices) < 3:
        return -math.inf
    d = distance_to_polygon_edge(n, e, vertices)
    return d if point_in_polygon(n, e, vertices) else -d


def _signed_circle(n: float, e: float, center, radius_m: float) -> float:
    """Signed distance to the circle's boundary, m: positive inside."""
    return radius_m - math.hypot(n - center[0], e - center[1])


def margin_m(fence: FenceAreas, n: float, e: float,
             home_ne_m: tuple[float, float] | None = None,
             max_hor_dist_m: float = 0.0) -> float:
    """Signed horizontal distance (m) from (n, e) to the allowed region's boundary.

    Positive: inside the allowed region (module docstring), by that much; negative:
    outside, by that much. With no area and no horizontal limit, ``inf``. The margin of
    several inclusion areas is the largest (the point needs to be in one of them); of
    exclusion areas, the smallest; the result is the smallest of the three kinds.
    ``max_hor_dist_m`` > 0 (GF_MAX_HOR_DIST) adds a circle of that radius around
    ``home_ne_m``.
    """
    inclusion = -math.inf
    has_inclusion = False
    exclusion = math.inf
    for poly in fence.polygons:
        s = _signed_polygon(n, e, poly.vertices_ne_m)
        if poly.inclusion:
            has_inclusion = True
            inclusion = s if s > inclusion else inclusion
        else:
            exclusion = -s if -s < exclusion else exclusion
    for circle in fence.circles:
        s = _signed_circle(n, e, circle.center_ne_m, circle.radius_m)
        if circle.inclusion:
            has_inclusion = True
            inclusion = s if s > inclusion else inclusion
        else:
            exclusion = -s if -s < exclusion else exclusion
    margin = min(inclusion if has_inclusion else math.inf, exclusion)
    if max_hor_dist_m > 0.0 and home_ne_m is not None:
        margin = min(margin, _signed_circle(n, e, home_ne_m, max_hor_dist_m))
    return margin


def area_violation(fence: FenceAreas, n: float, e: float) -> str | None:
    """Why (n, e) is outside the allowed areas ("outside inclusion polygon 1"), or None.

    Areas are numbered from 1 in upload order, polygons and circles separately.
    """
    inclusions: list[str] = []
    inside_inclusion = False
    for k, poly in enumerate(fence.polygons, 1):
        inside = point_in_polygon(n, e, poly.vertices_ne_m)
        if poly.inclusion:
            inclusions.append(f"polygon {k}")
            inside_inclusion = inside_inclusion or inside
        elif inside:
            return f"inside exclusion polygon {k}"
    for k, circle in enumerate(fence.circles, 1):
        inside = point_in_circle(n, e, circle.center_ne_m, circle.radius_m)
        if circle.inclusion:
            inclusions.append(f"circle {k}")
            inside_inclusion = inside_inclusion or inside
        elif inside:
            return f"inside exclusion circle {k}"
    if inclusions and not inside_inclusion:
        if len(inclusions) == 1:
            return f"outside inclusion {inclusions[0]}"
        return "outside every inclusion area"
    return None


def violation(fence: FenceAreas, pos_ned_m: tuple[float, float, float],
              home_ned_m: tuple[float, float, float] | None,
              max_hor_dist_m: float, max_ver_dist_m: float) -> str | None:
    """The first rule ``pos_ned_m`` breaks, as a person reads it, or None if none.

    ``max_*`` are GF_MAX_HOR_DIST / GF_MAX_VER_DIST (m, 0 = off), measured from
    ``home_ned_m`` (no home: those two are not checked).
    """
    n, e, d = pos_ned_m
    if home_ned_m is not None:
        if max_hor_dist_m > 0.0:
            dist = math.hypot(n - home_ned_m[0], e - home_ned_m[1])
            if dist > max_hor_dist_m:
                return f"max horizontal distance {dist:.1f} m > {max_hor_dist_m:g} m"
        if max_ver_dist_m > 0.0:
            height = home_ned_m[2] - d
            if height > max_ver_dist_m:
                return f"max vertical distance {height:.1f} m > {max_ver_dist_m:g} m"
    if fence.polygons or fence.circles:
        return area_violation(fence, n, e)
    return None


class Geofence:
    """The breach monitor: at most one report and one action per breach.

    ``check(pos, home, max_hor, max_ver)`` returns the breach text when a breach
    *begins* (the vehicle was inside at the previous check), else None; ``breached``
    says whether the last check found the vehicle outside. ``poll`` checks at
    ``CHECK_RATE_HZ`` of simulation time: the vehicle calls it when ``due_s`` (s) is
    reached.
    """

    def __init__(self) -> None:
        self.areas = FenceAreas()
        self.breached = False
        self.last_breach: str | None = None
        self.due_s = -math.inf   # the next check's time (s of simulation time)

    def poll(self, t_s: float, pos_ned_m: tuple[float, float, float],
             home_ned_m: tuple[float, float, float] | None, action: int,
             max_hor_dist_m: float, max_ver_dist_m: float) -> str | None:
        """The check due at ``t_s`` (the next is due ``1 / CHECK_RATE_HZ`` later): the
        text of a breach that begins now, else None. ``action`` is ``GF_ACTION``: with
        ``NONE``, or nothing to check, nothing is a breach."""
        self.due_s = t_s + _CHECK_PERIOD_S
        if action == GeofenceAction.NONE or not self.enabled(max_hor_dist_m, max_ver_dist_m):
            self.breached = False
            return None
        return self.check(pos_ned_m, home_ned_m, max_hor_dist_m, max_ver_dist_m)

    def enabled(self, max_hor_dist_m: float, max_ver_dist_m: float) -> bool:
        """Is there anything to check (an area, or a distance limit)?"""
        return bool(self.areas.polygons or self.areas.circles
                    or max_hor_dist_m > 0.0 or max_ver_dist_m > 0.0)

    def check(self, pos_ned_m: tuple[float, float, float],
              home_ned_m: tuple[float, float, float] | None,
              max_hor_dist_m: float, max_ver_dist_m: float) -> str | None:
        """Check now; the text of a breach that begins at this check, else None."""
        why = violation(self.areas, pos_ned_m, home_ned_m, max_hor_dist_m, max_ver_dist_m)
        began = why is not None and not self.breached
        self.breached = why is not None
        if began:
            self.last_breach = why
            return why
        return None

    def reset(self) -> None:
        """Forget a breach in progress (new areas, or disarmed)."""
        self.breached = False
        self.last_breach = None
