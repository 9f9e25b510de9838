"""Ground-station mission files: QGroundControl ``.plan`` (JSON) and ``QGC WPL 110``.

- ``.plan``: ``{"fileType": "Plan", "mission": {"version": 2, "items": [...],
  "plannedHomePosition": [lat, lon, alt AMSL], ...}, "geoFence": {"polygons": [...],
  "circles": [...]}, "rallyPoints": {...}}``. ``SimpleItem``s carry ``command``,
  ``frame``, ``params`` (seven, ``null`` = NaN as QGC writes them; 5-7 are lat, lon,
  alt) and ``autoContinue``. ``ComplexItem``s (survey, corridor scan, structure scan)
  are QGC's own generators: they are named in one line and left out (QGC uploads their
  expanded waypoints, which ``--vehicle-mission`` then flies).
- ``QGC WPL 110``: one item per line, tab-separated: index, current, frame, command,
  param1-4, lat, lon, alt, autocontinue. Line 0 is the home position (frame 0, AMSL),
  as MAVProxy and QGC write it.

``read_waypoint_file`` gives a :class:`WaypointFile`; ``.mission(home)`` converts it
(``planner.mission_items``) around the vehicle's home, or the file's own.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from planner.errors import MissionError
from planner.mission_items import MissionItem, waypoint_mission
from planner.waypoint_mission import WaypointMission

WPL_HEADER = "QGC WPL 110"


@dataclass(frozen=True)
class WaypointFile:
    """The items of a ground-station file, before conversion around a home."""

    name: str
    source: str
    items: tuple[MissionItem, ...]
    fence_items: tuple[MissionItem, ...] = ()
    planned_home: tuple[float, float, float] | None = None
    home_item: MissionItem | None = None
    skipped: tuple[str, ...] = field(default=())

    def mission(self, home: tuple[float, float, float] | None = None) -> WaypointMission:
        """The waypoint mission around ``home`` (default: the file's planned home)."""
        home = home if home is not None else self.planned_home
        if home is None:
            raise MissionError(f"{self.source}: the file has no home position; fly it "
                               "on a vehicle, whose home is used")
        wm = waypoint_mission(list(self.items), home, self.name, self.source,
                              list(self.fence_items), self.home_item)
        if self.skipped:
            wm = type(wm)(**{**wm.__dict__, "skipped": self.skipped + wm.skipped})
        return wm


def is_waypoint_file(path: Path, head: bytes) -> bool:
    """Whether a file is one of these formats, by its content (and ``.plan``)."""
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    return text.startswith(WPL_HEADER.encode()) or path.suffix == ".plan" or (
        text.startswith(b"{") and b'"fileType"' in head and b'"Plan"' in head)


def is_waypoint_path(path: str | Path) -> bool:
    """Whether the file at ``path`` is one of these formats (False if unreadable)."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            return is_waypoint_file(p, f.read(4096))
    except OSError:
        return False


def read_waypoint_file(path: str | Path) -> WaypointFile:
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise MissionError(f"{p}: cannot read: {exc.strerror or exc}") from None
    return parse_waypoint_file(data, str(p))


def parse_waypoint_file(data: bytes, source: str) -> WaypointFile:
    """A ``.plan`` or ``QGC WPL 110`` file's bytes (told by the WPL header)."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MissionError(f"{source}: not UTF-8 text (byte {exc.start})") from None
    if text.lstrip().startswith(WPL_HEADER):
        return parse_wpl(text, source)
    return parse_qgc_plan(text, source)


def _num(value, where: str) -> float:
    """A number from JSON: ``null`` is NaN (QGC writes unused params as null)."""
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MissionError(f"{where}: expected a number, got {value!r}")
    return float(value)


def parse_qgc_plan(text: str, source: str = "<plan>") -> WaypointFile:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionError(f"{source}: not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionError(f"{source}: not a QGroundControl plan (fileType \"Plan\")")
    mission = doc.get("mission")
    if not isinstance(mission, dict) or not isinstance(mission.get("items"), list):
        raise MissionError(f"{source}: mission.items is missing")
    home = None
    ph = mission.get("plannedHomePosition")
    if ph is not None:
        if not (isinstance(ph, list) and len(ph) == 3):
            raise MissionError(f"{source}: mission.plannedHomePosition must be "
                               "[lat, lon, alt]")
        home = tuple(_num(v, f"{source}: mission.plannedHomePosition") for v in ph)
        if not all(math.isfinite(v) for v in home):
            home = None
    items, skipped = [], []
    for k, raw in enumerate(mission["items"]):
        where = f"{source}: mission.items[{k}]"
        if not isinstance(raw, dict):
            raise MissionError(f"{where}: must be an object")
        kind = raw.get("type")
        if kind != "SimpleItem":
            skipped.append(f"mission.items[{k}]: {kind or 'untyped'} item "
                           f"({raw.get('complexItemType', '?')}) not read")
            continue
        params = raw.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise MissionError(f"{where}: params must be a list of 7 numbers")
        p = [_num(v, where) for v in params]
        command, frame = raw.get("command"), raw.get("frame")
        if not isinstance(command, int) or not isinstance(frame, int):
            raise MissionError(f"{where}: command and frame must be integers")
        items.append(MissionItem(len(items), frame, command, *p[:4], p[4], p[5], p[6],
                                 int(bool(raw.get("autoContinue", True)))))
    fence_items = _geofence(doc.get("geoFence"), source)
    return WaypointFile(Path(source).stem, source, tuple(items), tuple(fence_items), home,
                        skipped=tuple(skipped))


def _geofence(fence, source: str) -> list[MissionItem]:
    """``geoFence`` polygons and circles as FENCE mission items (as QGC uploads them)."""
    if fence is None:
        return []
    if not isinstance(fence, dict):
        raise MissionError(f"{source}: geoFence must be an object")
    out: list[MissionItem] = []
    for k, poly in enumerate(fence.get("polygons") or []):
        where = f"{source}: geoFence.polygons[{k}]"
        vertices = poly.get("polygon") if isinstance(poly, dict) else None
        if not isinstance(vertices, list) or len(vertices) < 3:
            raise MissionError(f"{where}: needs a polygon of at least 3 [lat, lon] points")
        command = 5001 if poly.get("inclusion", True) else 5002
        for v in vertices:
            if not (isinstance(v, list) and len(v) == 2):
                raise MissionError(f"{where}: each vertex must be [lat, lon]")
            out.append(MissionItem(len(out), 0, command, float(len(vertices)),
                                   lat_deg=_num(v[0], where), lon_deg=_num(v[1], where),
                                   mission_type=1))
    for k, circ in enumerate(fence.get("circles") or []):
        where = f"{source}: geoFence.circles[{k}]"
        c = circ.get("circle") if isinstance(circ, dict) else None
        if not isinstance(c, dict) or not isinstance(c.get("center"), list) \
                or len(c["center"]) != 2:
            raise MissionError(f"{where}: needs circle.center [lat, lon] and radius")
        command = 5003 if circ.get("inclusion", True) else 5004
        out.append(MissionItem(len(out), 0, command, _num(c.get("radius"), where),
                               lat_deg=_num(c["center"][0], where),
                               lon_deg=_num(c["center"][1], where), mission_type=1))
    return out


def parse_wpl(text: str, source: str = "<wpl>") -> WaypointFile:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].strip().startswith(WPL_HEADER):
        raise MissionError(f"{source}: not a {WPL_HEADER} file")
    items = []
    for ln, line in enumerate(lines[1:], start=2):
        cols = line.split()
        if len(cols) != 12:
            raise MissionError(f"{source}: line {ln}: expected 12 columns, got {len(cols)}")
        try:
            seq, _current, frame, command = (int(c) for c in cols[:4])
            p = [float(c) for c in cols[4:11]]
            auto = int(cols[11])
        except ValueError:
            raise MissionError(f"{source}: line {ln}: not numbers: {line.strip()!r}") from None
        items.append(MissionItem(seq, frame, command, *p[:4], p[4], p[5], p[6], auto))
    if not items:
        raise MissionError(f"{source}: no items")
    home_item = items[0]
    home = (home_item.lat_deg, home_item.lon_deg, home_item.alt_m)
    planned = home if home_item.frame == 0 and not (home[0] == 0 and home[1] == 0) else None
    return WaypointFile(Path(source).stem, source, tuple(items[1:]), (), planned, home_item)
