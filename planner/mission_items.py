"""MAVLink mission items (as a vehicle stores them, or as a ground station file holds
them) → a :class:`planner.waypoint_mission.WaypointMission` and its :class:`Fence`.

One conversion for every source: the vehicle's mission downloaded over MAVLink
(``bridge.mission_transfer``), a QGroundControl ``.plan`` and a ``QGC WPL 110`` file
(``planner.qgc_files``) all become :class:`MissionItem` lists first, then go through
``waypoint_mission``: positions from (lat, lon, alt) around home by the companion's
one projection (``planner.geodetic``), altitudes by the item's frame.

What the planner uses (PX4's multicopter semantics):

- ``NAV_WAYPOINT`` (16): a position; a hold time (param1) is named as unused, because
  a minimum-time plan through a waypoint does not stop there;
- ``NAV_TAKEOFF`` (22): its altitude is the start altitude;
- ``DO_CHANGE_SPEED`` (178): param2 (m/s; -1 = back to the limits') caps V_max from
  the next leg on;
- ``NAV_LAND`` (21), ``NAV_RETURN_TO_LAUNCH`` (20): only as the last item; a LAND with a
  position adds it as the last waypoint. The vehicle flies them after the plan;
- anything else is named in ``skipped``, one line, and left out.

Frames: ``GLOBAL`` / ``GLOBAL_INT`` (0, 5): altitude AMSL; ``GLOBAL_RELATIVE_ALT`` /
``_INT`` (3, 6): above home; ``MISSION`` (2): no position. Others are refused.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from planner.errors import MissionError
from planner.fence import Fence, FenceCircle, FencePolygon
from planner.geodetic import global_to_ned
from planner.waypoint_mission import Waypoint, WaypointMission

NAV_WAYPOINT, NAV_RTL, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED = 16, 20, 21, 22, 178
FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION = 5001, 5002
FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION = 5003, 5004
FRAME_GLOBAL, FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT = 0, 2, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6
_AMSL_FRAMES = (FRAME_GLOBAL, FRAME_GLOBAL_INT)
_RELATIVE_FRAMES = (FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT)
COMMAND_NAMES = {NAV_WAYPOINT: "NAV_WAYPOINT", NAV_RTL: "NAV_RETURN_TO_LAUNCH",
                 NAV_LAND: "NAV_LAND", NAV_TAKEOFF: "NAV_TAKEOFF",
                 DO_CHANGE_SPEED: "DO_CHANGE_SPEED", 17: "NAV_LOITER_UNLIM",
                 18: "NAV_LOITER_TURNS", 19: "NAV_LOITER_TIME", 112: "CONDITION_DELAY",
                 177: "DO_JUMP", 201: "DO_SET_ROI", 203: "DO_DIGICAM_CONTROL",
                 206: "DO_SET_CAM_TRIGG_DIST", 530: "SET_CAMERA_MODE",
                 2000: "IMAGE_START_CAPTURE", 2500: "VIDEO_START_CAPTURE"}


@dataclass(frozen=True)
class MissionItem:
    """One item as MISSION_ITEM_INT carries it, in degrees and metres (x, y scaled
    back from 1e7). ``mission_type``: 0 mission, 1 fence."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    autocontinue: int = 1
    mission_type: int = 0

    @property
    def name(self) -> str:
        return f"item {self.seq} ({COMMAND_NAMES.get(self.command, f'command {self.command}')})"

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(self).items()}


def _has_position(item: MissionItem) -> bool:
    return math.isfinite(item.lat_deg) and math.isfinite(item.lon_deg) and \
        not (item.lat_deg == 0.0 and item.lon_deg == 0.0)


def _local(item: MissionItem, home: tuple[float, float, float], where: str):
    """(n, e, d) of an item's position around home, by its frame's altitude reference."""
    if not (-90.0 <= item.lat_deg <= 90.0 and -180.0 <= item.lon_deg <= 180.0):
        raise MissionError(f"{where}: {item.name}: latitude/longitude out of range "
                           f"({item.lat_deg}, {item.lon_deg})")
    if not math.isfinite(item.alt_m):
        raise MissionError(f"{where}: {item.name}: altitude is not a number")
    if item.frame in _AMSL_FRAMES:
        alt_amsl = item.alt_m
    elif item.frame in _RELATIVE_FRAMES:
        alt_amsl = home[2] + item.alt_m
    else:
        raise MissionError(f"{where}: {item.name}: frame {item.frame} is not supported "
                           "(global AMSL or relative altitude only)")
    return global_to_ned(item.lat_deg, item.lon_deg, alt_amsl, *home)


def waypoint_mission(items: list[MissionItem], home: tuple[float, float, float],
                     name: str, source: str, fence_items: list[MissionItem] = (),
                     home_item: MissionItem | None = None) -> WaypointMission:
    """The waypoint mission of ``items`` around ``home`` (lat, lon deg, alt m AMSL).

    ``home_item``: a file's item 0 that only states home (a WPL file's first line), left
    out of the waypoints. Raises MissionError naming the item for what cannot be read.
    """
    where = source or name
    if not all(math.isfinite(v) for v in home):
        raise MissionError(f"{where}: home position is not known")
    waypoints: list[Waypoint] = []
    skipped: list[str] = []
    takeoff_alt = None
    cap: float | None = None
    end = "hold"
    for k, item in enumerate(items):
        last = k == len(items) - 1
        if end != "hold":
            raise MissionError(f"{where}: {item.name} follows the mission's "
                               f"{end.upper()}; only the last item may land or return")
        c = item.command
        if c == NAV_WAYPOINT:
            if not _has_position(item):
                skipped.append(f"{item.name}: no position")
                continue
            n, e, d = _local(item, home, where)
            if item.param1 and math.isfinite(item.param1) and item.param1 > 0:
                skipped.append(f"{item.name}: hold time {item.param1:g} s not flown")
            waypoints.append(Waypoint(f"wp{item.seq}", n, e, d, cap, item.seq))
        elif c == NAV_TAKEOFF:
            if waypoints:
                skipped.append(f"{item.name}: a takeoff after the first waypoint")
                continue
            if item.frame == FRAME_MISSION or not math.isfinite(item.alt_m):
                skipped.append(f"{item.name}: no altitude")
                continue
            takeoff_alt = -_local(MissionItem(item.seq, item.frame, c, lat_deg=home[0],
                                              lon_deg=home[1], alt_m=item.alt_m),
                                  home, where)[2]
        elif c == DO_CHANGE_SPEED:
            speed = item.param2
            if not math.isfinite(speed) or speed == -1 or speed < 0:
                cap = None
            elif speed == 0:
                raise MissionError(f"{where}: {item.name}: a speed of 0 m/s cannot be flown")
            else:
                cap = float(speed)
        elif c in (NAV_LAND, NAV_RTL):
            end = "land" if c == NAV_LAND else "rtl"
            if not last:
                continue  # reported by the check at the top of the next turn
            if c == NAV_LAND and _has_position(item):
                n, e, _d = _local(item, home, where) if item.frame != FRAME_MISSION \
                    else (0.0, 0.0, 0.0)
                d = waypoints[-1].d_m if waypoints else -(takeoff_alt or 0.0)
                waypoints.append(Waypoint(f"land{item.seq}", n, e, d, cap, item.seq))
        else:
            skipped.append(f"{item.name}: not used by the planner")
    fence = fence_from_items(list(fence_items), home, where)
    return WaypointMission(name=name, home=tuple(home), waypoints=tuple(waypoints),
                           takeoff_alt_m=takeoff_alt, end=end, skipped=tuple(skipped),
                           fence=fence, source=source,
                           items=tuple(i.to_dict() for i in
                                       ([home_item] if home_item else []) + list(items)))


def fence_from_items(items: list[MissionItem], home: tuple[float, float, float],
                     where: str = "fence") -> Fence:
    """FENCE items (polygon vertices in runs of param1, circles with radius param1)."""
    polygons, circles = [], []
    k = 0
    while k < len(items):
        item = items[k]
        c = item.command
        if c in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            count = int(item.param1) if math.isfinite(item.param1) else 0
            run = items[k:k + count]
            if count < 3 or len(run) < count or any(i.command != c for i in run):
                raise MissionError(f"{where}: fence {item.name}: a polygon needs "
                                   f"{max(count, 3)} vertices of the same kind")
            vertices = tuple(_ne(i, home, where) for i in run)
            polygons.append(FencePolygon(vertices, c == FENCE_POLYGON_INCLUSION))
            k += count
        elif c in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            if not (math.isfinite(item.param1) and item.param1 > 0):
                raise MissionError(f"{where}: fence {item.name}: radius must be > 0")
            circles.append(FenceCircle(_ne(item, home, where), float(item.param1),
                                       c == FENCE_CIRCLE_INCLUSION))
            k += 1
        else:
            raise MissionError(f"{where}: fence {item.name}: not a fence item")
    return Fence(tuple(polygons), tuple(circles))


def _ne(item: MissionItem, home, where: str) -> tuple[float, float]:
    if not _has_position(item) or not (-90 <= item.lat_deg <= 90
                                       and -180 <= item.lon_deg <= 180):
        raise MissionError(f"{where}: fence {item.name}: position out of range")
    n, e, _ = global_to_ned(item.lat_deg, item.lon_deg, home[2], *home)
    return n, e
