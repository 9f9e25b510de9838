"""The flight log: one MCAP file per flight, readable while it is written.

Channels (JSON encoding, JSON-schema schemas):

- ``/mavlink/in/<MSG>``: every MAVLink message received, one channel per type, its
  schema generated from pymavlink's field definitions (``bridge.schemas``);
- ``/mavlink/out/<MSG>``: every message the bridge sent (setpoints, commands);
- ``/vehicle/pose`` (``foxglove.PoseInFrame``, estimate), ``/vehicle/truth_pose`` (from
  SIM_STATE when the vehicle is a simulator), ``/plan/path`` (``foxglove.PosesInFrame``):
  what Foxglove's 3D panel shows, in frame ``ned``; ``/vehicle/location``
  (``foxglove.LocationFix``, from GLOBAL_POSITION_INT): what its Map panel shows;
- ``/plan/trajectory`` (the stored plan, ``mintime.trajectory`` JSON), ``/plan/execution``
  (the plan's start on the vehicle clock and its N/E offset), ``/plan/mission``
  (the mission file's text), ``/bridge/events`` (``foxglove.Log``), ``/vehicle/events``
  (``foxglove.Log``: PX4's EVENT messages as text, ``bridge.px4_events``).

Times: ``log_time`` is when the bridge received (or sent) the message, wall clock in ns
since the Unix epoch; ``publish_time`` is the vehicle-clock time (ns since its boot) the
message refers to: its own stamp where PX4 means it as one (``bridge.stamps``), else the
last "now" stamp the vehicle sent before it, else the bridge's estimate of the vehicle's
clock at its arrival (``bridge.vehicle_clock``; ``VehicleLink``). A
record written before the bridge has any estimate (the first heartbeat, a refusal before
the vehicle answered) waits, and is written once there is one (``vehicle_ns``); only a
log whose vehicle was never heard has records at publish_time 0.

A pose or a fix with a value that is not finite is not written (``skipped`` counts it):
its schema has numbers there, and JSON would carry null.

The live view (``live``, a ``bridge.live_view.LiveView``, or None): every record written
is also published to it, on the same topic with the same schema, at its publish time.

Crash safety: the writer closes a chunk and flushes the file at least every
``flush_interval_s`` of wall time, so a killed bridge leaves a file whose complete
chunks a streaming reader recovers; ``close`` writes the summary and index.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import orjson
from mcap.writer import CompressionType, Writer
from pymavlink.dialects.v20 import common as mavlink2

from bridge.foxglove_schemas import location_fix
from bridge.schemas import FOXGLOVE, foxglove_time, mavlink_json, mavlink_schema, pose

#: a record's payload: its bytes, or a function of its publish time (ns) giving them
Payload = bytes | Callable[[int], bytes]
LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
#: MAVLink severities / event log levels (0 emergency .. 7 debug) as foxglove.Log levels
_FOXGLOVE_LEVEL_OF_MAVLINK = {0: 5, 1: 5, 2: 5, 3: 4, 4: 3, 5: 2, 6: 2, 7: 1}


class FlightLog:
    """An MCAP flight log being written."""

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None,
                 flush_interval_s: float = 0.5) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=256 * 1024,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="mintime")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._channel_info: dict[int, tuple[str, str, bytes]] = {}   # (topic, schema, text)
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.messages = 0
        #: poses and fixes not written: a value not finite
        self.skipped = 0
        self.closed = False
        #: where every record written is published too (``bridge.live_view.LiveView``),
        #: or None
        self.live = None
        #: log_time (ns) -> the vehicle's clock then (ns), or None while not known: what
        #: a record written with ``publish_ns=None`` is stamped with (``VehicleLink``)
        self.vehicle_ns: Callable[[int], int | None] = lambda _log_ns: None
        self._pending: list[tuple[int, Payload, int]] = []   # (channel, payload, log_ns)
        if metadata:
            self._writer.add_metadata("mintime", {k: str(v) for k, v in metadata.items()})
            self._writer.flush()

    # -- channels -----------------------------------------------------------------------

    def _schema(self, name: str, data: bytes) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._writer.register_schema(name=name, encoding="jsonschema", data=data)
            self._schemas[name] = sid
        return sid

    def _channel(self, topic: str, schema_name: str, schema_data: bytes) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schema(schema_name, schema_data)
            cid = self._writer.register_channel(topic=topic, message_encoding="json",
                                                schema_id=sid)
            self._channels[topic] = cid
            self._channel_info[cid] = (topic, schema_name, schema_data)
        return cid

    def _write(self, cid: int, payload: Payload, log_ns: int, publish_ns: int | None) -> None:
        """Write a record; with ``publish_ns`` None, stamped with ``vehicle_ns(log_ns)``, or
        kept until that is known. ``payload``: bytes, or bytes built from the stamp."""
        if publish_ns is None or self._pending:
            if self._pending and self.vehicle_ns(self._pending[0][2]) is not None:
                self._write_pending()
            if publish_ns is None:
                publish_ns = self.vehicle_ns(log_ns)
                if publish_ns is None:
                    self._pending.append((cid, payload, log_ns))
                    return
        self._add(cid, payload, log_ns, publish_ns)

    def _write_pending(self, fallback_ns: int | None = None) -> None:
        """The records that waited for the vehicle's clock, stamped with it now that it is
        known (``fallback_ns`` where it never was)."""
        pending, self._pending = self._pending, []
        for cid, payload, log_ns in pending:
            stamp = self.vehicle_ns(log_ns)
            self._add(cid, payload, log_ns, fallback_ns if stamp is None else stamp)

    def _add(self, cid: int, payload: Payload, log_ns: int, publish_ns: int) -> None:
        if callable(payload):
            payload = payload(publish_ns)
        self._writer.add_message(channel_id=cid, log_time=log_ns, data=payload,
                                 publish_time=publish_ns, sequence=self.messages)
        self.messages += 1
        if self.live is not None:   # never blocks, never raises
            topic, schema_name, schema = self._channel_info[cid]
            self.live.publish(topic, schema_name, schema, payload, publish_ns)
        now = time.monotonic()
        if now - self._last_flush >= self._flush_interval_s:
            self._writer.flush()
            self._last_flush = now

    # -- what gets logged ---------------------------------------------------------------

    def mavlink(self, msg, direction: str, log_ns: int, publish_ns: int | None) -> None:
        """A MAVLink message received (``direction="in"``) or sent (``"out"``)."""
        name = msg.get_type()
        topic = f"/mavlink/{direction}/{name}"
        cid = self._channels.get(topic)
        if cid is None:  # the schema is built once per message type
            # The message's own class: the plan-id dialect's MISSION_CURRENT has fields
            # pymavlink's common does not (planner.mavlink_dialect).
            cls = type(msg) if hasattr(msg, "fieldnames") else \
                mavlink2.mavlink_map.get(msg.get_msgId())
            if cls is None:
                return
            cid = self._channel(topic, f"mavlink.{name}", mavlink_schema(cls))
        self._write(cid, mavlink_json(msg), log_ns, publish_ns)

    def foxglove(self, topic: str, schema: str, payload: dict, log_ns: int,
                 publish_ns: int | None) -> None:
        self._write(self._foxglove_channel(topic, schema),
                    orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY), log_ns,
                    publish_ns)

    def _foxglove_channel(self, topic: str, schema: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:  # the schema's JSON is built once per channel
            cid = self._channel(topic, schema, json.dumps(FOXGLOVE[schema]).encode())
        return cid

    def pose(self, topic: str, n: float, e: float, d: float, q_wxyz, log_ns: int,
             publish_ns: int | None) -> None:
        """A ``foxglove.PoseInFrame`` in frame ``ned`` (m; quaternion body to NED, w x y
        z); skipped (``skipped``) if a value is not finite."""
        if not all(map(math.isfinite, (n, e, d, *q_wxyz))):
            self.skipped += 1
            return
        self._stamped(topic, "foxglove.PoseInFrame",
                      lambda ns: {"timestamp": foxglove_time(ns), "frame_id": "ned",
                                  "pose": pose(n, e, d, q_wxyz)}, log_ns, publish_ns)

    def location(self, topic: str, lat_deg: float, lon_deg: float, alt_m: float,
                 log_ns: int, publish_ns: int | None) -> None:
        """A ``foxglove.LocationFix`` (WGS-84 deg, m AMSL) for a Map panel; skipped
        (``skipped``) if a value is not finite."""
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m)):
            self.skipped += 1
            return
        self._stamped(topic, "foxglove.LocationFix",
                      lambda ns: location_fix(lat_deg, lon_deg, alt_m, ns), log_ns, publish_ns)

    def event(self, level: str, text: str, log_ns: int, publish_ns: int | None) -> None:
        self._stamped("/bridge/events", "foxglove.Log",
                      lambda ns: {"timestamp": foxglove_time(ns), "level": LEVELS.get(level, 2),
                                  "message": text, "name": "bridge", "file": "", "line": 0},
                      log_ns, publish_ns)

    def vehicle_event(self, level: int, text: str, log_ns: int, publish_ns: int | None) -> None:
        """What the vehicle said (a PX4 EVENT decoded; ``level``: its MAVLink log level,
        0 emergency .. 7 debug) on ``/vehicle/events``."""
        self._stamped("/vehicle/events", "foxglove.Log",
                      lambda ns: {"timestamp": foxglove_time(ns),
                                  "level": _FOXGLOVE_LEVEL_OF_MAVLINK.get(level, 2),
                                  "message": text, "name": "vehicle", "file": "", "line": 0},
                      log_ns, publish_ns)

    def _stamped(self, topic: str, schema: str, build: Callable[[int], dict], log_ns: int,
                 publish_ns: int | None) -> None:
        """A Foxglove message whose payload carries its own time (``build(publish_ns)``),
        built once that time is known."""
        cid = self._foxglove_channel(topic, schema)
        self._write(cid, lambda ns: orjson.dumps(build(ns),
                                                 option=orjson.OPT_SERIALIZE_NUMPY),
                    log_ns, publish_ns)

    def document(self, topic: str, schema_name: str, schema: dict, doc: dict, log_ns: int,
                 publish_ns: int | None = None) -> None:
        """A one-off JSON document (the plan, the mission file); stamped with the
        vehicle's clock at ``log_ns`` unless ``publish_ns`` is given."""
        cid = self._channel(topic, schema_name, json.dumps(schema).encode())
        self._write(cid, json.dumps(doc, separators=(",", ":"), allow_nan=False).encode(),
                    log_ns, publish_ns)
        self._writer.flush()

    # -- lifecycle ----------------------------------------------------------------------

    def flush(self) -> None:
        if not self.closed:
            self._writer.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the summary and index; the file is then complete."""
        if self.closed:
            return
        try:
            self._write_pending(fallback_ns=0)
        finally:
            self.closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
