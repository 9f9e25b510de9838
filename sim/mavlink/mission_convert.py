"""Mission items as they cross the wire: what is accepted, how it is kept, what it becomes.

The mission protocol (``sim/mavlink/mission_protocol.py``) keeps every uploaded item as a
:class:`WireItem`: the fields of its ``MISSION_ITEM_INT`` as uploaded (a float
``MISSION_ITEM``'s latitude and longitude scaled to degE7), so that a download returns them
unchanged. Each item is checked as it arrives (``nav_item`` for a MISSION item,
``check_fence_item`` for a FENCE item), and a refusal carries the ``MAV_MISSION_RESULT``
the upload ends with (:class:`ItemError`). Once an upload is complete its items become the
vehicle's ``NavItem`` tuple or ``FenceAreas`` (``sim/mission_items.py``), in local NED
around the vehicle's home, through ``Home.to_local`` (the one geodetic conversion):
relative altitudes are above home, AMSL ones minus home's altitude, and d = -altitude.

What is accepted follows PX4 (``mavlink_mission.cpp`` ``parse_mavlink_mission_item``) for
the items this vehicle flies:

- MISSION: ``NAV_WAYPOINT`` (16: param1 hold s, param2 acceptance radius m, param4 yaw
  deg), ``NAV_TAKEOFF`` (22: param4 yaw), ``NAV_LAND`` (21: param4 yaw) in the global
  frames ``GLOBAL`` / ``GLOBAL_RELATIVE_ALT`` and their ``_INT`` forms (0, 3, 5, 6);
  ``NAV_RETURN_TO_LAUNCH`` (20) and ``DO_CHANGE_SPEED`` (178: param1 speed type 0 air / 1
  ground, param2 m/s, -1 default) in ``MAV_FRAME_MISSION`` (2), or a global frame.
- FENCE: ``NAV_FENCE_POLYGON_VERTEX_INCLUSION/EXCLUSION`` (5001/5002, param1 = vertex
  count, at least 3), ``NAV_FENCE_CIRCLE_INCLUSION/EXCLUSION`` (5003/5004, param1 = radius
  m), ``NAV_FENCE_RETURN_POINT`` (5000, kept for download, not used), in global frames.
- RALLY: ``NAV_RALLY_POINT`` (5100) with a position, in global frames: kept for download
  (``check_rally_item``), not flown to (PX4 stores any item it can parse in a rally
  plan; this vehicle takes rally points only).

Anything else: ``MAV_MISSION_UNSUPPORTED`` (command) or ``MAV_MISSION_UNSUPPORTED_FRAME``.
Unused parameters may be NaN (MAVSDK and QGC send NaN for "default"). A latitude or
longitude out of range is ``MAV_MISSION_INVALID_PARAM5_X`` / ``PARAM6_Y``; NaN (a float
item) or INT32_MAX (an ``_INT`` item, the COMMAND_INT convention for "not set") on a
waypoint or landing means "where the vehicle is" (``NavItem.pos_ned_m`` None), as PX4
flies it. A takeoff keeps its altitude only with a position (``NavItem`` has no "here at
this altitude"), so it needs one.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Sequence

from pymavlink.dialects.v20 import common as m

from planner.geodetic import Home
from sim.mission_items import FenceAreas, FenceCircle, FencePolygon, NavItem, NavKind
from sim.records import record

MISSION, FENCE, RALLY, ALL = (m.MAV_MISSION_TYPE_MISSION, m.MAV_MISSION_TYPE_FENCE,
                              m.MAV_MISSION_TYPE_RALLY, m.MAV_MISSION_TYPE_ALL)
INT32_MAX = 2**31 - 1   # x/y "not set" in an _INT item
FRAME_MISSION = m.MAV_FRAME_MISSION
#: the global frames items may use, and the ``_INT`` alias PX4 returns on download
INT_FRAME = {m.MAV_FRAME_GLOBAL: m.MAV_FRAME_GLOBAL_INT,
             m.MAV_FRAME_GLOBAL_RELATIVE_ALT: m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
             m.MAV_FRAME_GLOBAL_INT: m.MAV_FRAME_GLOBAL_INT,
             m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
RELATIVE_FRAMES = frozenset((m.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))
#: how far an altitude may lie from home's (m): beyond, the item is refused (PARAM7)
MAX_ALTITUDE_FROM_HOME_M = 10_000.0

NAV_KIND = {m.MAV_CMD_NAV_WAYPOINT: NavKind.WAYPOINT, m.MAV_CMD_NAV_TAKEOFF: NavKind.TAKEOFF,
            m.MAV_CMD_NAV_LAND: NavKind.LAND, m.MAV_CMD_NAV_RETURN_TO_LAUNCH: NavKind.RTL,
            m.MAV_CMD_DO_CHANGE_SPEED: NavKind.CHANGE_SPEED}
POSITION_KINDS = frozenset((NavKind.WAYPOINT, NavKind.TAKEOFF, NavKind.LAND))
POLYGON_CMDS = frozenset((m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                          m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION))
CIRCLE_CMDS = frozenset((m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                         m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION))
FENCE_CMDS = POLYGON_CMDS | CIRCLE_CMDS | {m.MAV_CMD_NAV_FENCE_RETURN_POINT}
INCLUSION_CMDS = frozenset((m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                            m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION))

_INVALID_PARAM = (None, m.MAV_MISSION_INVALID_PARAM1, m.MAV_MISSION_INVALID_PARAM2,
                  m.MAV_MISSION_INVALID_PARAM3, m.MAV_MISSION_INVALID_PARAM4,
                  m.MAV_MISSION_INVALID_PARAM5_X, m.MAV_MISSION_INVALID_PARAM6_Y,
                  m.MAV_MISSION_INVALID_PARAM7)
_CRC_ITEM = struct.Struct("<HBBffffiif")


class ItemError(ValueError):
    """An item (or a set of items) the vehicle refuses: ``result`` is the
    ``MAV_MISSION_RESULT`` the upload's MISSION_ACK carries, ``reason`` a line for a person."""

    def __init__(self, result: int, reason: str) -> None:
        super().__init__(reason)
        self.result = result
        self.reason = reason


@record
class WireItem:
    """One mission item as uploaded (``MISSION_ITEM_INT`` fields; x/y in degE7 for global
    frames, param5/param6 as integers otherwise; z in m)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


def _float_to_int_param(value: float, scale: float) -> int:
    if not math.isfinite(value):
        return INT32_MAX
    return max(-INT32_MAX, min(INT32_MAX, round(value * scale)))


def wire_item(msg) -> WireItem:
    """The stored form of a ``MISSION_ITEM_INT`` or (float, deprecated) ``MISSION_ITEM``.

    A float item's global position is scaled to degE7 (NaN: INT32_MAX, "not set");
    ItemError for a float item in an ``_INT`` frame (PX4 refuses it: UNSUPPORTED_FRAME)
    or a float latitude/longitude out of range (PARAM5_X / PARAM6_Y).
    """
    x, y = msg.x, msg.y
    if msg.get_msgId() == m.MAVLINK_MSG_ID_MISSION_ITEM:
        if msg.frame in (m.MAV_FRAME_GLOBAL_INT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            raise ItemError(m.MAV_MISSION_UNSUPPORTED_FRAME,
                            f"item {msg.seq}: frame {msg.frame} needs MISSION_ITEM_INT")
        if msg.frame in INT_FRAME:
            if math.isfinite(x) and abs(x) > 90.0:
                raise ItemError(m.MAV_MISSION_INVALID_PARAM5_X,
                                f"item {msg.seq}: latitude {x:g} deg out of range")
            if math.isfinite(y) and abs(y) > 180.0:
                raise ItemError(m.MAV_MISSION_INVALID_PARAM6_Y,
                                f"item {msg.seq}: longitude {y:g} deg out of range")
            x, y = _float_to_int_param(x, 1e7), _float_to_int_param(y, 1e7)
        else:
            x, y = _float_to_int_param(x, 1.0), _float_to_int_param(y, 1.0)
    return WireItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                    msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)


def download_frame(frame: int) -> int:
    """The frame a download reports: PX4 returns the ``_INT`` alias of a global frame."""
    return INT_FRAME.get(frame, frame)


def _lat_lon_deg(item: WireItem) -> tuple[float, float] | None:
    """(lat, lon) in degrees, or None if not set; ItemError if out of range."""
    if item.x == INT32_MAX or item.y == INT32_MAX:
        return None
    if abs(item.x) > 900_000_000:
        raise ItemError(m.MAV_MISSION_INVALID_PARAM5_X,
                        f"item {item.seq}: latitude {item.x * 1e-7:g} deg out of range")
    if abs(item.y) > 1_800_000_000:
        raise ItemError(m.MAV_MISSION_INVALID_PARAM6_Y,
                        f"item {item.seq}: longitude {item.y * 1e-7:g} deg out of range")
    return item.x * 1e-7, item.y * 1e-7


def _optional(item: WireItem, n: int, default: float, low: float = 0.0) -> float:
    """Parameter ``n``: NaN gives ``default``; infinite or below ``low``: INVALID_PARAMn."""
    value = getattr(item, f"param{n}")
    if math.isnan(value):
        return default
    if not math.isfinite(value) or value < low:
        raise ItemError(_INVALID_PARAM[n], f"item {item.seq}: param{n} = {value:g} invalid")
    return value


def _yaw_rad(item: WireItem) -> float | None:
    """param4 (deg): NaN → None (the vehicle chooses); wrapped to [-pi, pi) rad."""
    deg = item.param4
    if math.isnan(deg):
        return None
    if not math.isfinite(deg):
        raise ItemError(m.MAV_MISSION_INVALID_PARAM4, f"item {item.seq}: yaw {deg:g} invalid")
    return (math.radians(deg) + math.pi) % (2 * math.pi) - math.pi


def _altitude_amsl_m(item: WireItem, home: Home) -> float:
    if not math.isfinite(item.z):
        raise ItemError(m.MAV_MISSION_INVALID_PARAM7, f"item {item.seq}: altitude {item.z:g} "
                        "invalid")
    alt = home.alt_m + item.z if item.frame in RELATIVE_FRAMES else item.z
    if abs(alt - home.alt_m) > MAX_ALTITUDE_FROM_HOME_M:
        raise ItemError(m.MAV_MISSION_INVALID_PARAM7, f"item {item.seq}: altitude {item.z:g} m "
                        "too far from home's")
    return alt


def nav_item(item: WireItem, home: Home) -> NavItem:
    """The vehicle's form of a MISSION item, around ``home``; ItemError if refused."""
    kind = NAV_KIND.get(item.command)
    if kind is None:
        raise ItemError(m.MAV_MISSION_UNSUPPORTED,
                        f"item {item.seq}: command {item.command} not supported")
    if kind in POSITION_KINDS:
        if item.frame not in INT_FRAME:
            raise ItemError(m.MAV_MISSION_UNSUPPORTED_FRAME,
                            f"item {item.seq}: frame {item.frame} not supported")
        yaw = _yaw_rad(item)
        lat_lon = _lat_lon_deg(item)
        if kind is NavKind.LAND:
            if lat_lon is None:
                return NavItem(item.seq, kind, None, yaw_rad=yaw)
            alt = _altitude_amsl_m(item, home) if math.isfinite(item.z) else home.alt_m
            return NavItem(item.seq, kind, home.to_local(*lat_lon, alt), yaw_rad=yaw)
        if lat_lon is None and kind is NavKind.TAKEOFF:
            raise ItemError(m.MAV_MISSION_INVALID_PARAM5_X,
                            f"item {item.seq}: takeoff needs a position")
        alt = _altitude_amsl_m(item, home)
        pos = None if lat_lon is None else home.to_local(*lat_lon, alt)
        if kind is NavKind.TAKEOFF:
            return NavItem(item.seq, kind, pos, yaw_rad=yaw)
        return NavItem(item.seq, kind, pos, hold_s=_optional(item, 1, 0.0),
                       acceptance_m=_optional(item, 2, 0.0), yaw_rad=yaw)
    if item.frame != FRAME_MISSION and item.frame not in INT_FRAME:
        raise ItemError(m.MAV_MISSION_UNSUPPORTED_FRAME,
                        f"item {item.seq}: frame {item.frame} not supported")
    if kind is NavKind.RTL:
        return NavItem(item.seq, kind)
    speed_type = _optional(item, 1, 1.0)
    if speed_type not in (0.0, 1.0):   # 2, 3: climb/descent speeds, not flown here
        raise ItemError(m.MAV_MISSION_INVALID_PARAM1,
                        f"item {item.seq}: speed type {speed_type:g} not supported")
    speed = item.param2
    if math.isnan(speed) or speed == -1.0:
        return NavItem(item.seq, kind, speed_m_s=None)   # back to the default
    if not (math.isfinite(speed) and speed > 0.0):
        raise ItemError(m.MAV_MISSION_INVALID_PARAM2, f"item {item.seq}: speed {speed:g} invalid")
    return NavItem(item.seq, kind, speed_m_s=speed)


def _vertex_count(item: WireItem) -> int:
    n = item.param1
    if not math.isfinite(n) or n < 3 or abs(n - round(n)) > 1e-3:
        raise ItemError(m.MAV_MISSION_INVALID_PARAM1,
                        f"item {item.seq}: polygon vertex count {n:g} invalid (at least 3)")
    return round(n)


def _check_placed(item: WireItem, commands, what: str) -> None:
    """ItemError unless ``item`` is one of ``commands``, in an INT frame, with a position
    (what a FENCE and a RALLY item have in common)."""
    if item.command not in commands:
        raise ItemError(m.MAV_MISSION_UNSUPPORTED,
                        f"item {item.seq}: command {item.command} is not a {what}")
    if item.frame not in INT_FRAME:
        raise ItemError(m.MAV_MISSION_UNSUPPORTED_FRAME,
                        f"item {item.seq}: frame {item.frame} not supported")
    if _lat_lon_deg(item) is None:
        raise ItemError(m.MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: {what} needs "
                        "a position")


def check_fence_item(item: WireItem) -> None:
    """ItemError if a FENCE item is refused (command, frame, position, param1)."""
    _check_placed(item, FENCE_CMDS, "fence item")
    if item.command in POLYGON_CMDS:
        _vertex_count(item)
    elif item.command in CIRCLE_CMDS:
        r = item.param1
        if not (math.isfinite(r) and r > 0.0):
            raise ItemError(m.MAV_MISSION_INVALID_PARAM1,
                            f"item {item.seq}: circle radius {r:g} invalid")


def check_rally_item(item: WireItem) -> None:
    """ItemError if a RALLY item is refused (command, frame, position)."""
    _check_placed(item, (m.MAV_CMD_NAV_RALLY_POINT,), "rally point")
    if not math.isfinite(item.z):
        raise ItemError(m.MAV_MISSION_INVALID_PARAM7,
                        f"item {item.seq}: altitude {item.z:g} invalid")


def fence_areas(items: Sequence[WireItem], home: Home) -> FenceAreas:
    """The fence areas of a complete FENCE upload (items already checked), in local NED
    around ``home``. A polygon is ``param1`` consecutive vertex items of one command;
    ItemError (MAV_MISSION_INVALID) if one is cut short."""
    polygons, circles = [], []
    i = 0
    while i < len(items):
        item = items[i]
        if item.command in POLYGON_CMDS:
            n = _vertex_count(item)
            group = items[i:i + n]
            if len(group) < n or any(v.command != item.command or _vertex_count(v) != n
                                     for v in group):
                raise ItemError(m.MAV_MISSION_INVALID, f"polygon at item {item.seq}: fewer "
                                f"than its {n} vertices follow")
            vertices = tuple(home.to_local(*_lat_lon_deg(v), home.alt_m)[:2] for v in group)
            polygons.append(FencePolygon(vertices, item.command in INCLUSION_CMDS))
            i += n
            continue
        if item.command in CIRCLE_CMDS:
            center = home.to_local(*_lat_lon_deg(item), home.alt_m)[:2]
            circles.append(FenceCircle(center, item.param1, item.command in INCLUSION_CMDS))
        i += 1
    return FenceAreas(tuple(polygons), tuple(circles))


def plan_id(items: Sequence[WireItem]) -> int:
    """The plan's opaque id (MISSION_ACK / MISSION_COUNT ``opaque_id``, MISSION_CURRENT
    ``mission_id``/``fence_id``/``rally_points_id``): a CRC-32 of its items, as PX4
    computes one, so that it changes whenever the plan does and repeats when the same plan
    is uploaded again (lockstep flights stay deterministic). 0 for no plan, never 0 for a plan."""
    crc = 0
    for it in items:
        crc = zlib.crc32(_CRC_ITEM.pack(it.command, download_frame(it.frame), it.autocontinue,
                                        it.param1, it.param2, it.param3, it.param4, it.x,
                                        it.y, it.z), crc)
    return (crc or 1) if items else 0
