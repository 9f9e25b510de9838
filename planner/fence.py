"""Geofence areas in the local frame, and the check of a whole plan against them.

A fence is what a ground station uploads as FENCE items (or draws in a QGroundControl
``.plan``'s ``geoFence``): inclusion and exclusion polygons and circles, plus the
vehicle's ``GF_MAX_HOR_DIST`` / ``GF_MAX_VER_DIST`` (distance from home, height above
home; 0 or None: not set). Semantics as PX4's navigator (``geofence.cpp``): a position
is allowed when it is inside at least one inclusion area (if there is any), outside
every exclusion area, and within the distance limits.

``Fence.margin_m(n, e, up)`` is the signed distance (m) to the nearest boundary that
matters: positive inside the allowed region, negative outside it. A plan is accepted
when every sample keeps at least ``margin`` metres (``check_plan``); the first sample
that does not is reported with its segment and time, so the refusal can say where.

All positions are local NED around home, north and east in metres; altitudes up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FencePolygon:
    """A polygon: vertices (north, east) in m, in order (either winding)."""

    vertices_ne_m: tuple[tuple[float, float], ...]
    inclusion: bool

    def __post_init__(self) -> None:
        if len(self.vertices_ne_m) < 3:
            raise ValueError(f"a fence polygon needs at least 3 vertices, got "
                             f"{len(self.vertices_ne_m)}")

    def contains(self, n: float, e: float) -> bool:
        """Even-odd rule (a point on an edge may fall either way)."""
        inside = False
        v = self.vertices_ne_m
        j = len(v) - 1
        for i in range(len(v)):
            (ni, ei), (nj, ej) = v[i], v[j]
            if (ei > e) != (ej > e) and n < (nj - ni) * (e - ei) / (ej - ei) + ni:
                inside = not inside
            j = i
        return inside

    def boundary_distance_m(self, n: float, e: float) -> float:
        """Distance (m) from (n, e) to the nearest edge."""
        best = math.inf
        v = self.vertices_ne_m
        for i in range(len(v)):
            (n0, e0), (n1, e1) = v[i - 1], v[i]
            dn, de = n1 - n0, e1 - e0
            length2 = dn * dn + de * de
            t = 0.0 if length2 == 0.0 else max(0.0, min(1.0, ((n - n0) * dn + (e - e0) * de)
                                                         / length2))
            best = min(best, math.hypot(n - (n0 + t * dn), e - (e0 + t * de)))
        return best

    def signed_inside_m(self, n: float, e: float) -> float:
        """Distance to the boundary, positive inside the polygon, negative outside."""
        d = self.boundary_distance_m(n, e)
        return d if self.contains(n, e) else -d


@dataclass(frozen=True)
class FenceCircle:
    """A circle: centre (north, east) and radius, m."""

    center_ne_m: tuple[float, float]
    radius_m: float
    inclusion: bool

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and self.radius_m > 0.0):
            raise ValueError(f"a fence circle needs a radius > 0, got {self.radius_m!r}")

    def signed_inside_m(self, n: float, e: float) -> float:
        return self.radius_m - math.hypot(n - self.center_ne_m[0], e - self.center_ne_m[1])


@dataclass(frozen=True)
class Fence:
    """Every fence area and distance limit (None: not set)."""

    polygons: tuple[FencePolygon, ...] = ()
    circles: tuple[FenceCircle, ...] = ()
    max_horizontal_m: float | None = None
    max_vertical_m: float | None = None

    @property
    def empty(self) -> bool:
        return not (self.polygons or self.circles or self.max_horizontal_m
                    or self.max_vertical_m)

    def areas(self):
        """(name, area) of every polygon and circle, named as a person counts them."""
        out = []
        for kind, items in (("polygon", self.polygons), ("circle", self.circles)):
            for incl in (True, False):
                chosen = [a for a in items if a.inclusion is incl]
                for i, a in enumerate(chosen, 1):
                    out.append((f"{'inclusion' if incl else 'exclusion'} {kind} {i}", a))
        return out

    def margin_m(self, n: float, e: float, up: float) -> tuple[float, str]:
        """(signed margin in m, the boundary it is measured to): positive = allowed."""
        best, what = math.inf, "no fence"
        inclusions = [(name, a) for name, a in self.areas() if a.inclusion]
        if inclusions:
            inc, inc_name = max((a.signed_inside_m(n, e), name) for name, a in inclusions)
            best, what = inc, inc_name
        for name, a in self.areas():
            if not a.inclusion:
                m = -a.signed_inside_m(n, e)
                if m < best:
                    best, what = m, name
        if self.max_horizontal_m:
            m = self.max_horizontal_m - math.hypot(n, e)
            if m < best:
                best, what = m, f"GF_MAX_HOR_DIST {self.max_horizontal_m:g} m"
        if self.max_vertical_m:
            m = self.max_vertical_m - up
            if m < best:
                best, what = m, f"GF_MAX_VER_DIST {self.max_vertical_m:g} m"
        return best, what

    def to_dict(self) -> dict:
        """The fence as JSON (what the flight log records)."""
        return {"polygons": [{"inclusion": p.inclusion,
                              "vertices_ne_m": [list(v) for v in p.vertices_ne_m]}
                             for p in self.polygons],
                "circles": [{"inclusion": c.inclusion, "center_ne_m": list(c.center_ne_m),
                             "radius_m": c.radius_m} for c in self.circles],
                "max_horizontal_m": self.max_horizontal_m,
                "max_vertical_m": self.max_vertical_m}

    @staticmethod
    def from_dict(doc: dict) -> Fence:
        return Fence(tuple(FencePolygon(tuple(tuple(v) for v in p["vertices_ne_m"]),
                                        bool(p["inclusion"])) for p in doc.get("polygons", ())),
                     tuple(FenceCircle(tuple(c["center_ne_m"]), float(c["radius_m"]),
                                       bool(c["inclusion"])) for c in doc.get("circles", ())),
                     doc.get("max_horizontal_m"), doc.get("max_vertical_m"))


@dataclass(frozen=True)
class FenceCheck:
    """The result of ``check_plan``: the smallest margin over the plan and where."""

    min_margin_m: float
    t_s: float
    segment: int          # 0-based index of the plan segment at t_s
    pos_ned_m: tuple[float, float, float]
    boundary: str
    required_m: float

    @property
    def ok(self) -> bool:
        return self.min_margin_m >= self.required_m

    def message(self, segment_names: list[str] | None = None) -> str:
        seg = segment_names[self.segment] if segment_names else f"segment {self.segment + 1}"
        n, e, d = self.pos_ned_m
        side = "inside the fence" if self.min_margin_m >= 0 else "outside the fence"
        return (f"the plan comes within {self.min_margin_m:.2f} m of {self.boundary} "
                f"({side}; {self.required_m:g} m required) on {seg} at t = {self.t_s:.2f} s "
                f"(N {n:.1f} E {e:.1f} alt {-d:.1f} m)")


def check_plan(trajectory, fence: Fence, margin_m: float = 1.0,
               dt_s: float = 0.05) -> FenceCheck | None:
    """The plan's closest approach to the fence (None if there is no fence).

    Every ``dt_s`` of plan time (and each segment's end), the trajectory's NED position
    is tested; at 0.05 s and the 3 m/s of a small quadrotor that is a sample every
    15 cm, well inside a 1 m margin.
    """
    if fence.empty:
        return None
    t = np.append(np.arange(0.0, trajectory.duration_s, dt_s), trajectory.duration_s)
    pos = np.asarray(trajectory.sample(t).pos_ned_m)
    worst = None
    for k in range(len(t)):
        n, e, d = (float(v) for v in pos[k])
        m, what = fence.margin_m(n, e, -d)
        if worst is None or m < worst[0]:
            worst = (m, k, what)
    m, k, what = worst
    ends = np.cumsum([s.duration_s for s in trajectory.segments])
    segment = int(min(np.searchsorted(ends, t[k], side="left"), len(ends) - 1))
    return FenceCheck(m, float(t[k]), segment, tuple(float(v) for v in pos[k]), what,
                      margin_m)
