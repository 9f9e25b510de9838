"""A ground station's waypoint mission as a planner mission (the joint mode's input).

A pilot's mission fixes positions only: QGroundControl, a ``QGC WPL 110`` file or the
vehicle's own mission list give waypoints, a takeoff altitude, speed changes and how it
ends (land, return to launch, or nothing: hold). :class:`WaypointMission` holds that in
the local NED frame around home; ``to_mission`` turns it into a
:class:`planner.mission_types.Mission` the planner solves:

- q0 is where the flight starts (the vehicle's position, or home), at the takeoff
  altitude (a TAKEOFF item) or the first waypoint's, at rest (V = 0.01 m/s), heading
  toward the first waypoint; the bridge climbs there before the plan starts;
- one configuration per waypoint, at its position. Headings and speeds at interior
  waypoints are only the sequential pass's guesses (heading along the bisector of the
  two legs, speed lower the sharper the turn); ``free_interior`` makes ``plan_mission``
  solve them jointly (the paper's configurations with only the positions fixed);
- the last waypoint at rest, heading along the last leg (the vehicle lands or returns
  from there, flown by the vehicle itself after the plan);
- a ``DO_CHANGE_SPEED`` caps V_max on every leg after it (``segment_speed_max_m_s``).

A mission whose waypoints (and start) are all at one altitude is planned with the 2D
model at that altitude; otherwise with the 3D model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from planner.errors import MissionError
from planner.fence import Fence
from planner.limits import Limits
from planner.mission_types import (
    DEFAULT_ALTITUDE_M,
    DEFAULT_MAX_INTERVAL_S,
    Configuration,
    Mission,
)

#: waypoints closer than this (m) to the previous one are the same point (a takeoff
#: item at the start position, a duplicated waypoint): no zero-length segment is planned
SAME_POINT_M = 0.5
#: nodes per segment for waypoint missions: RK4 multiple shooting is accurate at this
#: many, and fewer nodes keep a many-waypoint joint problem quick to solve
NODES_PER_SEGMENT = 40
REST_SPEED_M_S = 0.01


@dataclass(frozen=True)
class Waypoint:
    """A waypoint in local NED around home (m); ``speed_max_m_s``: the cap in force on
    the leg that reaches it (a DO_CHANGE_SPEED before it), or None (the limits')."""

    name: str
    n_m: float
    e_m: float
    d_m: float
    speed_max_m_s: float | None = None
    seq: int | None = None      # the mission item it came from


@dataclass(frozen=True)
class WaypointMission:
    """A positions-only mission, in local NED around ``home`` (lat, lon deg, alt m AMSL).

    ``end``: "land", "rtl" or "hold" (what the vehicle does after the plan; a LAND
    item's position is already the last waypoint); ``skipped``: one line per item the
    planner cannot use; ``items``: the items as read (JSON), for the log.
    """

    name: str
    home: tuple[float, float, float]
    waypoints: tuple[Waypoint, ...]
    takeoff_alt_m: float | None = None
    end: str = "hold"
    skipped: tuple[str, ...] = ()
    fence: Fence = field(default_factory=Fence)
    source: str = ""
    items: tuple[dict, ...] = ()

    def to_mission(self, limits: Limits, start_ned_m: tuple[float, float] | None = None,
                   nodes_per_segment: int = NODES_PER_SEGMENT) -> Mission:
        """The planner mission from ``start_ned_m`` (north, east; default home)."""
        if not self.waypoints:
            raise MissionError(f"{self.source or self.name}: the mission has no waypoint "
                               "the planner can fly" + (f" ({'; '.join(self.skipped)})"
                                                        if self.skipped else ""))
        n0, e0 = start_ned_m if start_ned_m is not None else (0.0, 0.0)
        first = self.waypoints[0]
        alt0 = self.takeoff_alt_m if self.takeoff_alt_m is not None else -first.d_m
        points = [Waypoint("start", n0, e0, -alt0)]
        for wp in self.waypoints:
            last = points[-1]
            if math.dist((wp.n_m, wp.e_m, wp.d_m), (last.n_m, last.e_m, last.d_m)) \
                    < SAME_POINT_M:
                continue
            points.append(wp)
        if len(points) < 2:
            raise MissionError(f"{self.source or self.name}: every waypoint is where the "
                               "flight starts: nothing to plan")
        alts = [-p.d_m for p in points]
        dim = 2 if max(alts) - min(alts) < 0.01 else 3
        caps = []
        for p in points[1:]:
            cap = limits.speed_max_m_s if p.speed_max_m_s is None \
                else min(limits.speed_max_m_s, p.speed_max_m_s)
            if cap <= limits.speed_min_m_s:
                raise MissionError(f"{self.source or self.name}: {p.name}: speed "
                                   f"{cap:g} m/s is at or below the minimum speed")
            caps.append(cap)
        configs = _configurations(points, caps)
        return Mission(name=self.name, dim=dim, configurations=tuple(configs),
                       limits=limits, nodes_per_segment=nodes_per_segment,
                       altitude_m=alts[0] if dim == 2 else DEFAULT_ALTITUDE_M,
                       max_interval_s=DEFAULT_MAX_INTERVAL_S,
                       description=f"{len(self.waypoints)} waypoints from "
                                   f"{self.source or 'the vehicle'}", source=self.source,
                       source_text="", free_interior=True,
                       segment_speed_max_m_s=tuple(caps) if any(
                           c < limits.speed_max_m_s for c in caps) else ())


def _bearing(a: Waypoint, b: Waypoint) -> float:
    return math.atan2(b.e_m - a.e_m, b.n_m - a.n_m)


def _unwrap_near(angle: float, ref: float) -> float:
    return ref + math.remainder(angle - ref, 2 * math.pi)


def _configurations(points: list[Waypoint], caps: list[float]) -> list[Configuration]:
    """Configurations through ``points`` (flight-path angle 0: a guess the joint solve
    frees in 3D): interior headings on the legs' bisector and speeds by the turn,
    unwrapped so that a heading never jumps by a turn."""
    out = []
    heading = _bearing(points[0], points[1])
    for i, p in enumerate(points):
        if i == 0:
            speed = REST_SPEED_M_S
        elif i == len(points) - 1:
            heading = _unwrap_near(_bearing(points[i - 1], p), heading)
            speed = REST_SPEED_M_S
        else:
            a_in = _bearing(points[i - 1], p)
            turn = math.remainder(_bearing(p, points[i + 1]) - a_in, 2 * math.pi)
            heading = _unwrap_near(a_in + turn / 2, heading)
            cap = min(caps[i - 1], caps[i])
            speed = max(2 * REST_SPEED_M_S, cap * max(0.2, 0.5 * (1 + math.cos(turn))) * 0.8)
        out.append(Configuration(
            name=p.name, x_m=p.n_m, y_m=p.e_m, z_m=-p.d_m, pitch_rad=0.0,
            heading_rad=heading, speed_m_s=speed))
    return out
