"""The flight log: one MCAP file per flight, readable while it is written.

Channels (JSON encoding, JSON-schema schemas):

- ``/mavlink/in/<MSG>``: every MAVLink message received, one channel per type, its
  schema generated from pymavlink's field definitions (``bridge.schemas``);
- ``/mavlink/out/<MSG>``: every message the bridge sent (setpoints, commands);
- ``/vehicle/pose`` (``foxglove.PoseInFrame``, estimate), ``/vehicle/truth_pose`` (from
  SIM_STATE when the vehicle is a simulator), ``/plan/path`` (``foxglove.PosesInFrame``):
  what Foxglove's 3D panel shows, in frame ``ned``;
- ``/plan/trajectory`` (the stored plan, ``mintime.trajectory`` JSON), ``/plan/execution``
  (the plan's start on the vehicle clock and its N/E offset), ``/plan/mission``
  (the mission file's text), ``/bridge/events`` (``foxglove.Log``).

Times: ``log_time`` is when the bridge received (or sent) the message, wall clock in ns
since the Unix epoch; ``publish_time`` is the message's own time stamp on the vehicle's
clock (``time_boot_ms`` / ``time_usec``, in ns), or the bridge's estimate of that clock
for messages without one.

Crash safety: the writer closes a chunk and flushes the file at least every
``flush_interval_s`` of wall time, so a killed bridge leaves a file whose complete
chunks a streaming reader recovers; ``close`` writes the summary and index.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import orjson
from mcap.writer import CompressionType, Writer
from pymavlink.dialects.v20 import common as mavlink2

from bridge.schemas import FOXGLOVE, foxglove_time, mavlink_json, mavlink_schema, pose

LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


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
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.messages = 0
        self.closed = False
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
        return cid

    def _write(self, cid: int, payload: bytes, log_ns: int, publish_ns: int) -> None:
        self._writer.add_message(channel_id=cid, log_time=log_ns, data=payload,
                                 publish_time=publish_ns, sequence=self.messages)
        self.messages += 1
        now = time.monotonic()
        if now - self._last_flush >= self._flush_interval_s:
            self._writer.flush()
            self._last_flush = now

    # -- what gets logged ---------------------------------------------------------------

    def mavlink(self, msg, direction: str, log_ns: int, publish_ns: int) -> None:
        """A MAVLink message received (``direction="in"``) or sent (``"out"``)."""
        name = msg.get_type()
        topic = f"/mavlink/{direction}/{name}"
        cid = self._channels.get(topic)
        if cid is None:  # the schema is built once per message type
            # The message's own class: the plan-id dialect's MISSION_CURRENT has fields
            # pymavlink's common does not (bridge.mavlink_dialect).
            cls = type(msg) if hasattr(msg, "fieldnames") else \
                mavlink2.mavlink_map.get(msg.get_msgId())
            if cls is None:
                return
            cid = self._channel(topic, f"mavlink.{name}", mavlink_schema(cls))
        self._write(cid, mavlink_json(msg), log_ns, publish_ns)

    def foxglove(self, topic: str, schema: str, payload: dict, log_ns: int,
                 publish_ns: int) -> None:
        cid = self._channels.get(topic)
        if cid is None:  # the schema's JSON is built once per channel
            cid = self._channel(topic, schema, json.dumps(FOXGLOVE[schema]).encode())
        self._write(cid, orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY), log_ns,
                    publish_ns)

    def pose(self, topic: str, n: float, e: float, d: float, q_wxyz, log_ns: int,
             publish_ns: int) -> None:
        self.foxglove(topic, "foxglove.PoseInFrame",
                      {"timestamp": foxglove_time(publish_ns), "frame_id": "ned",
                       "pose": pose(n, e, d, q_wxyz)}, log_ns, publish_ns)

    def event(self, level: str, text: str, log_ns: int, publish_ns: int) -> None:
        self.foxglove("/bridge/events", "foxglove.Log",
                      {"timestamp": foxglove_time(publish_ns), "level": LEVELS.get(level, 2),
                       "message": text, "name": "bridge", "file": "", "line": 0},
                      log_ns, publish_ns)

    def document(self, topic: str, schema_name: str, schema: dict, doc: dict, log_ns: int,
                 publish_ns: int = 0) -> None:
        """A one-off JSON document (the plan, the mission file)."""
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
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
