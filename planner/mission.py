"""Mission files: a list of configurations (Eq. 3) plus limits, in the paper's units.

``load_mission`` reads any mission file and tells its format by its content: a
QGroundControl ``.plan`` or ``QGC WPL 110`` file goes to ``planner.qgc_files``,
anything else is the TOML below (``parse_mission``). Both give a
:class:`planner.mission_types.Mission`.

A TOML mission::

    [mission]
    name = "paper_2d"
    model = "2d"               # "2d" (fixed altitude, Section V-A) or "3d"
    altitude_m = 2.5           # 2d only: height above home the plan is flown at
    nodes_per_segment = 84     # N of Eq. 19-21
    max_interval_s = 5.0       # cap on h = t_f / (N - 1) (optional)

    [limits]                   # optional: any key overrides Table I
    speed_max_m_s = 0.2        # also pitch_max_deg, speed_min_m_s, pitch_rate_max_deg_s,
                               # heading_rate_max_deg_s, accel_max_m_s2

    [[configurations]]         # q0, q1, ..., qf in flight order
    name = "q0"                # optional, defaults to q<index>
    x_m = 0.0                  # north (m)
    y_m = 0.0                  # east (m)
    z_m = 0.0                  # 3d only: altitude, up (m)
    pitch_deg = 0.0            # 3d only: flight-path angle θ (deg)
    heading_deg = 0.0          # ψ from north toward east (deg), never wrapped
    speed_m_s = 0.01           # V (m/s)

Unknown keys, missing fields, non-numbers, NaN and inf are errors that name the file,
the table and the key; nothing is silently defaulted except what is documented here.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

from planner.errors import MissionError
from planner.limits import SMALL_QUADROTOR, TABLE_I, Limits
from planner.mission_types import (
    DEFAULT_ALTITUDE_M,
    DEFAULT_MAX_INTERVAL_S,
    Configuration,
    Mission,
)
from planner.missions import shipped
from planner.qgc_files import is_waypoint_file, parse_waypoint_file

_MISSION_KEYS = {"name", "description", "model", "altitude_m", "nodes_per_segment",
                 "max_interval_s"}
_CONFIG_KEYS = {2: ("x_m", "y_m", "heading_deg", "speed_m_s"),
                3: ("x_m", "y_m", "z_m", "pitch_deg", "heading_deg", "speed_m_s")}


class _Where:
    """Formats error locations: 'mission.toml: configurations[2] (q2): speed_m_s ...'."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, place: str, message: str) -> MissionError:
        return MissionError(f"{self.source}: {place}: {message}")


def _number(where: _Where, place: str, table: dict, key: str, *, required: bool = True,
            default: float | None = None) -> float:
    if key not in table:
        if required:
            raise where.error(place, f"missing required key {key!r}")
        return default  # type: ignore[return-value]
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise where.error(place, f"{key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise where.error(place, f"{key} must be finite, got {value!r}")
    return float(value)


def _check_keys(where: _Where, place: str, table: Any, allowed: set[str] | tuple) -> None:
    if not isinstance(table, dict):
        raise where.error(place, f"must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise where.error(place, f"unknown key(s) {', '.join(map(repr, unknown))}; "
                                 f"allowed: {', '.join(sorted(allowed))}")


def parse_mission(text: str, source: str = "<mission>") -> Mission:
    """Parse and validate mission TOML text. Raises MissionError naming the place."""
    where = _Where(source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"{source}: not valid TOML: {exc}") from None
    _check_keys(where, "top level", doc, {"mission", "limits", "configurations"})

    head = doc.get("mission")
    if head is None:
        raise where.error("top level", "missing the [mission] table")
    _check_keys(where, "[mission]", head, _MISSION_KEYS)
    model_name = head.get("model")
    if model_name not in ("2d", "3d"):
        raise where.error("[mission]", f"model must be \"2d\" or \"3d\", got {model_name!r}")
    dim = 2 if model_name == "2d" else 3
    name = head.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise where.error("[mission]", f"name must be a non-empty string, got {name!r}")
    description = head.get("description", "")
    if not isinstance(description, str):
        raise where.error("[mission]", "description must be a string")
    nodes = head.get("nodes_per_segment", 84)
    if isinstance(nodes, bool) or not isinstance(nodes, int) or not 3 <= nodes <= 5000:
        raise where.error("[mission]", f"nodes_per_segment must be an integer in 3..5000, "
                                       f"got {nodes!r}")
    if dim == 3 and "altitude_m" in head:
        raise where.error("[mission]", "altitude_m is for 2d missions; 3d configurations "
                                       "carry z_m")
    altitude = _number(where, "[mission]", head, "altitude_m", required=False,
                       default=DEFAULT_ALTITUDE_M)
    max_interval = _number(where, "[mission]", head, "max_interval_s", required=False,
                           default=DEFAULT_MAX_INTERVAL_S)
    if max_interval <= 0:
        raise where.error("[mission]", f"max_interval_s must be > 0, got {max_interval}")

    limits = TABLE_I
    if "limits" in doc:
        table = doc["limits"]
        _check_keys(where, "[limits]", table, set(Limits.FILE_KEYS))
        overrides = {}
        for key, (field_name, conv) in Limits.FILE_KEYS.items():
            if key in table:
                overrides[field_name] = conv(_number(where, "[limits]", table, key))
        try:
            limits = replace(TABLE_I, **overrides)
        except ValueError as exc:
            raise where.error("[limits]", str(exc)) from None

    raw = doc.get("configurations")
    if not isinstance(raw, list) or len(raw) < 2:
        raise where.error("top level", "need at least two [[configurations]] (start and end)")
    configs = []
    names_seen: set[str] = set()
    for i, table in enumerate(raw):
        label = table.get("name", f"q{i}") if isinstance(table, dict) else f"q{i}"
        place = f"configurations[{i}] ({label})"
        _check_keys(where, place, table, set(_CONFIG_KEYS[dim]) | {"name"})
        if not isinstance(label, str) or not label:
            raise where.error(place, f"name must be a non-empty string, got {label!r}")
        if label in names_seen:
            raise where.error(place, f"duplicate configuration name {label!r}")
        names_seen.add(label)
        values = {key: _number(where, place, table, key) for key in _CONFIG_KEYS[dim]}
        configs.append(Configuration(
            name=label,
            x_m=values["x_m"],
            y_m=values["y_m"],
            z_m=values.get("z_m", altitude),
            pitch_rad=math.radians(values.get("pitch_deg", 0.0)),
            heading_rad=math.radians(values["heading_deg"]),
            speed_m_s=values["speed_m_s"],
        ))
    return Mission(name=name, dim=dim, configurations=tuple(configs), limits=limits,
                   nodes_per_segment=nodes, altitude_m=altitude, max_interval_s=max_interval,
                   description=description, source=source, source_text=text)


def load_mission(path: str | Path, limits: Limits | None = None) -> Mission:
    """Read and validate a mission file (a path, or the name of a shipped mission).

    A QGroundControl ``.plan`` or ``QGC WPL 110`` file (told by its content) is a
    waypoint mission around the file's planned home (``planner.qgc_files``), planned
    with ``limits`` (default ``SMALL_QUADROTOR``); ``limits`` also replaces a TOML
    mission's own.
    """
    p = Path(path)
    if not p.exists() and not p.suffix:
        try:
            p = shipped(str(path))
        except FileNotFoundError as exc:
            raise MissionError(str(exc)) from None
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise MissionError(f"{p}: cannot read mission file: {exc.strerror or exc}") from None
    if is_waypoint_file(p, data[:4096]):
        wm = parse_waypoint_file(data, str(p)).mission()
        mission = wm.to_mission(limits or SMALL_QUADROTOR)
        return replace(mission, notes=wm.skipped, source_text=data.decode("utf-8",
                                                                          "replace"))
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MissionError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    mission = parse_mission(text, str(p))
    return mission if limits is None else replace(mission, limits=limits)
