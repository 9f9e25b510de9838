"""JSON schemas for the flight log and the live view: MAVLink messages from pymavlink's
field definitions, and the Foxglove schemas a viewer understands (``foxglove.PoseInFrame``,
``foxglove.LocationFix``, ...).

A MAVLink channel's schema is generated from the message class (field names, C types,
array lengths, units), so every message type pymavlink knows gets a precise schema
without a hand-written list. NaN and infinities, which JSON cannot carry, are written
as ``null`` (the schema allows it for float fields).
"""

from __future__ import annotations

import json

import orjson

_INT_TYPES = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t",
              "uint64_t", "uint8_t_mavlink_version"}
_FLOAT_TYPES = {"float", "double"}


def _field_schema(ctype: str, length: int, unit: str | None) -> dict:
    if ctype == "char":
        schema: dict = {"type": "string"}
    elif ctype in _FLOAT_TYPES:
        schema = {"type": ["number", "null"]}
    elif ctype in _INT_TYPES:
        schema = {"type": "integer"}
    else:
        schema = {}
    if length and ctype != "char":
        schema = {"type": "array", "items": schema, "maxItems": length}
    if unit:
        schema["description"] = f"unit: {unit}"
    return schema


def mavlink_schema(msg_class) -> bytes:
    """JSON schema (bytes) of a pymavlink message class."""
    units = getattr(msg_class, "fieldunits_by_name", {}) or {}
    props = {name: _field_schema(ctype, length, units.get(name))
             for name, ctype, length in zip(msg_class.fieldnames, msg_class.fieldtypes,
                                            msg_class.array_lengths, strict=True)}
    props["_src"] = {"type": "array", "items": {"type": "integer"},
                     "description": "source system and component"}
    props["_seq"] = {"type": "integer",
                     "description": "MAVLink packet sequence number (0-255, per sender)"}
    schema = {"title": f"mavlink.{msg_class.msgname}", "type": "object", "properties": props}
    return json.dumps(schema).encode()


def _json_default(value):
    """What orjson does not encode itself: bytes (a char array of a message the bridge
    built) as the text it holds."""
    if isinstance(value, (bytes, bytearray)):
        return value.decode("utf-8", "replace").rstrip("\x00")
    raise TypeError(f"{type(value).__name__} is not a MAVLink field value")


_JSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


def mavlink_json(msg) -> bytes:
    """A pymavlink message as the JSON its channel's schema describes: its fields, and
    ``_src`` (system, component) and ``_seq``. NaN and ±inf become null (orjson's
    rule), bytes their text, numpy values numbers. Hot path: one call per message
    logged (~270 a simulated second), so the fields are read from the message's
    ``__dict__`` and every conversion is left to orjson."""
    attrs = msg.__dict__
    d = {name: attrs[name] for name in msg.fieldnames}
    d["_src"] = [msg.get_srcSystem(), msg.get_srcComponent()]
    d["_seq"] = msg.get_seq()
    return orjson.dumps(d, option=_JSON_OPTIONS, default=_json_default)


_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}

# The vehicle on a map and the frame that stands the scene upright: the part of each
# published schema that we fill, with its published required fields, so a message built
# by ``bridge.foxglove_schemas`` validates against the published one.
_TIME_REQUIRED = {"type": "object", "title": "time",
                  "properties": {"sec": {"type": "integer", "minimum": 0},
                                 "nsec": {"type": "integer", "minimum": 0,
                                          "maximum": 999_999_999}},
                  "required": ["sec", "nsec"]}
_VEC3_REQUIRED = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"},
                  "required": list("xyz")}
_QUAT_REQUIRED = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"},
                  "required": list("xyzw")}

#: Foxglove schemas (https://docs.foxglove.dev/docs/visualization/message-schemas).
FOXGLOVE = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}},
    "foxglove.PosesInFrame": {
        "title": "foxglove.PosesInFrame", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "poses": {"type": "array", "items": _POSE}}},
    "foxglove.Log": {
        "title": "foxglove.Log", "type": "object",
        "properties": {"timestamp": _TIME, "level": {"type": "integer",
                                                     "description": "1 debug .. 5 fatal"},
                       "message": {"type": "string"}, "name": {"type": "string"},
                       "file": {"type": "string"}, "line": {"type": "integer"}}},
    #: a fix in WGS-84 for the Map panel; covariance ENU, m^2
    "foxglove.LocationFix": {
        "title": "foxglove.LocationFix", "type": "object",
        "properties": {
            "timestamp": _TIME_REQUIRED,
            "frame_id": {"type": "string"},
            "latitude": {"type": "number", "description": "deg, WGS-84"},
            "longitude": {"type": "number", "description": "deg, WGS-84"},
            "altitude": {"type": "number", "description": "m above mean sea level"},
            "position_covariance": {"type": "array", "items": {"type": "number"},
                                    "minItems": 9, "maxItems": 9,
                                    "description": "m^2, East-North-Up, row-major"},
            "position_covariance_type": {"type": "integer", "minimum": 0, "maximum": 3,
                                         "description": "0 unknown, 1 approximated, "
                                                        "2 diagonal known, 3 known"},
        },
        "required": ["timestamp", "frame_id", "latitude", "longitude", "altitude",
                     "position_covariance", "position_covariance_type"]},
    #: the pose of ``child_frame_id`` in ``parent_frame_id``
    "foxglove.FrameTransform": {
        "title": "foxglove.FrameTransform", "type": "object",
        "properties": {"timestamp": _TIME_REQUIRED, "parent_frame_id": {"type": "string"},
                       "child_frame_id": {"type": "string"}, "translation": _VEC3_REQUIRED,
                       "rotation": _QUAT_REQUIRED},
        "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation",
                     "rotation"]},
}


def foxglove_time(t_ns: int) -> dict:
    return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}


def pose(n: float, e: float, d: float, q_wxyz=(1.0, 0.0, 0.0, 0.0)) -> dict:
    """A Foxglove pose in frame ``ned`` (x north, y east, z down; quaternion body→NED)."""
    w, x, y, z = q_wxyz
    return {"position": {"x": n, "y": e, "z": d},
            "orientation": {"x": x, "y": y, "z": z, "w": w}}
