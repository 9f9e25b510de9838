"""What the vehicle flies in Mission mode and keeps as its geofence, in local NED.

The MAVLink mission protocol (``sim/mavlink/mission_protocol.py``) receives items in
global frames; once an upload is complete it converts them here, around the vehicle's
home (``planner.geodetic.Home``), and hands the result to the vehicle
(``Vehicle.load_mission`` / ``Vehicle.load_fence``). The vehicle's navigator
(``sim/navigator.py``) and geofence (``sim/geofence.py``) only ever see these types:
NED metres, radians, m/s, seconds.

``seq`` is always the MAVLink sequence number of the item the value came from, so that
``MISSION_CURRENT`` and ``MISSION_ITEM_REACHED`` can name it.
"""

from __future__ import annotations

from enum import Enum, IntEnum

from sim.records import record

Vec3 = tuple[float, float, float]


class NavKind(Enum):
    WAYPOINT = "waypoint"        # MAV_CMD_NAV_WAYPOINT (16)
    TAKEOFF = "takeoff"          # MAV_CMD_NAV_TAKEOFF (22)
    LAND = "land"                # MAV_CMD_NAV_LAND (21)
    RTL = "rtl"                  # MAV_CMD_NAV_RETURN_TO_LAUNCH (20)
    CHANGE_SPEED = "speed"       # MAV_CMD_DO_CHANGE_SPEED (178)


class MissionState(IntEnum):
    """MAVLink ``MISSION_STATE`` (MISSION_CURRENT.mission_state)."""

    UNKNOWN = 0
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


@record
class NavItem:
    """One mission item in the local frame.

    Attributes:
        seq: MAVLink sequence number of the item.
        kind: what it commands.
        pos_ned_m: target position (WAYPOINT, TAKEOFF: its altitude; LAND: where to
            land), or None where the item leaves it to the vehicle (NaN lat/lon in the
            item: "here"; RTL; CHANGE_SPEED).
        hold_s: time to hold at a waypoint once reached (param1), s.
        acceptance_m: acceptance radius (param2); 0 → the vehicle's ``NAV_ACC_RAD``.
        yaw_rad: heading at the waypoint (param4), or None: toward the next waypoint.
        speed_m_s: CHANGE_SPEED's ground speed (param2), or None (other items; -1 on
            the wire: back to the default).
    """

    seq: int
    kind: NavKind
    pos_ned_m: Vec3 | None = None
    hold_s: float = 0.0
    acceptance_m: float = 0.0
    yaw_rad: float | None = None
    speed_m_s: float | None = None


@record
class FencePolygon:
    """A polygon fence in local NED (north, east) vertices, m; ``inclusion`` or not."""

    vertices_ne_m: tuple[tuple[float, float], ...]
    inclusion: bool


@record
class FenceCircle:
    """A circular fence: centre (north, east) and radius, m; ``inclusion`` or not."""

    center_ne_m: tuple[float, float]
    radius_m: float
    inclusion: bool


@record
class FenceAreas:
    """Every fence area uploaded (FENCE items), in local NED."""

    polygons: tuple[FencePolygon, ...] = ()
    circles: tuple[FenceCircle, ...] = ()
