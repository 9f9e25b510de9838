"""Read a MAVLink telemetry log (``.tlog``: QGroundControl, MAVProxy) with pymavlink's own
log reader, into the channels of our MCAP logs, so the rest of the analysis reads both.

A tlog is records of an 8-byte big-endian timestamp (µs, the recorder's wall clock)
followed by one MAVLink frame. pymavlink's ``mavlogfile`` reads it (``robust_parsing``:
a damaged frame comes back as ``BAD_DATA`` and parsing resyncs on the next one), with
the dialect the bridge parses with (``planner.mavlink_dialect``: pymavlink's common with
the plan ids and PX4's events).

Channels, as the bridge writes them (``bridge.flight_log``):

- the vehicle is the (system, component) of the first HEARTBEAT of an autopilot
  (``autopilot`` not ``MAV_AUTOPILOT_INVALID``); its messages go to
  ``/mavlink/in/<MSG>``, everyone else's (a ground station's, a companion's, forwarded
  by MAVProxy) to ``/mavlink/out/<MSG>``: what was sent *to* the vehicle;
- payloads are the bridge's JSON (``bridge.schemas.mavlink_json``: fields, ``_src``,
  ``_seq``), or for a channel ``fields`` names only those fields, as typed columns
  (``field_columns``: what that JSON would give, a few bytes a value);
- ``log_time`` is the record's stamp; ``publish_time`` the message's own vehicle-clock
  stamp where PX4 means one (``bridge.stamps``) or, for a message without
  one, the last "now" stamp the vehicle sent before it, as the bridge does;
- the record sequence is the record's index: receipt order, for the loss count.

Channels are built as the file is read (``topic.Topic``), after a first look at its
start for the vehicle: a long tlog costs its channels' times and the payloads kept, not
a pymavlink object per message.

What could not be read is counted in ``notes`` (corrupt bytes, frames of a message id we
do not know); a file cut inside a frame is a partial log (``complete`` False, the bytes
after the last whole frame lost).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import common as m

from bridge.schemas import mavlink_json
from bridge.stamps import clock_stamp_s, sample_stamp_s
from planner.mavlink_dialect import import_mavutil, plan_ids_dialect
from tools.analysis.log_format import LogFileError
from tools.analysis.log_reader import RecoveredLog, Topic
from tools.analysis.topic import decode


def _messages(path: Path, counts: dict):
    """(record stamp s, message) of every message pymavlink reads from ``path``, in
    order; ``counts`` gathers ``bad_bytes``, ``unknown`` (type -> count) and ``read_to``
    (the end of the last record read, whole or corrupt)."""
    mavutil = import_mavutil()   # here: only a tlog needs it

    conn = mavutil.mavlogfile(str(path), robust_parsing=True)
    # Parse with the one dialect; no switching of pymavlink's global dialect on the
    # first byte (the v2 module reads MAVLink 1 frames too).
    conn.mav = plan_ids_dialect().MAVLink(conn)
    conn.mav.robust_parsing = True
    conn.first_byte = False
    try:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                break
            # what pymavlink has read, less what it holds unparsed: a cut inside the
            # next record's 8-byte stamp is read (and dropped) before the stamp is whole
            counts["read_to"] = conn.f.tell() - (len(conn.mav.buf) - conn.mav.buf_index)
            kind = msg.get_type()
            if kind == "BAD_DATA":
                counts["bad_bytes"] += len(msg.get_msgbuf())
            elif kind.startswith("UNKNOWN_"):
                counts["unknown"][kind] = counts["unknown"].get(kind, 0) + 1
            else:
                yield msg._timestamp, msg
    finally:
        conn.close()


def _first_things(path: Path) -> tuple[tuple[int, int] | None, float | None, bool]:
    """(the vehicle: the first autopilot's (system, component), or None; the first "now"
    stamp its system sent; any message at all), reading only as far as both are known."""
    vehicle, first_now, any_message = None, {}, False
    for _, msg in _messages(path, {"bad_bytes": 0, "unknown": {}, "read_to": 0}):
        any_message = True
        system = msg.get_srcSystem()
        if system not in first_now and (stamp := clock_stamp_s(msg)) is not None:
            first_now[system] = stamp
        if vehicle is None and msg.get_type() == "HEARTBEAT" \
                and msg.autopilot != m.MAV_AUTOPILOT_INVALID:
            vehicle = (system, msg.get_srcComponent())
        if vehicle is not None and vehicle[0] in first_now:
            break
    now = first_now.get((vehicle or (1, 1))[0])
    return vehicle, now, any_message


def read_tlog(path: str | Path, keep: Callable[[str], bool] | None = None,
              fields: dict | None = None, sink=None) -> RecoveredLog:
    """Read ``path`` (LogFileError if no MAVLink message in it can be read); ``keep``
    as ``log_reader.read_log``'s: the channels whose payloads are kept (None: all);
    ``fields``: channel -> the column specs kept of it (``Topic``'s ``fields``: typed
    columns in place of its JSON) for the kept channels it names; ``sink(channel, log_ns,
    publish_ns, payload)``: called with every message of every channel as it is read, its
    payload decoded as a kept channel's rows are (``csv_export.StreamedCsv``).

    Two passes: the first, as far as the vehicle and its first clock stamp are known
    (the vehicle's first HEARTBEAT, a second or so into a log); the second builds the
    channels one message at a time."""
    path = Path(path)
    try:
        size = os.path.getsize(path)
        vehicle, last_now, any_message = _first_things(path)
    except OSError as exc:
        raise LogFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    counts = {"bad_bytes": 0, "unknown": {}, "read_to": 0}
    if not any_message:
        for _ in _messages(path, counts):
            pass
        raise LogFileError(f"{path}: no MAVLink message could be read from it "
                           f"({size} bytes, {counts['bad_bytes']} of them corrupt)")
    vehicle = vehicle or (1, 1)   # PX4's, if no HEARTBEAT says
    topics: dict[str, Topic] = {}
    n = 0
    # A message without a stamp of its own is put where the bridge puts it: at the last
    # "now" stamp (bridge.stamps) the vehicle sent before it (the first one, for what
    # came before any).
    for k, (wall_s, msg) in enumerate(_messages(path, counts)):
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        own = sample_stamp_s(msg) if src == vehicle else None
        now = clock_stamp_s(msg) if src == vehicle else None
        if now is not None:
            last_now = now
        name = f"/mavlink/{'in' if src == vehicle else 'out'}/{msg.get_type()}"
        topic = topics.get(name)
        if topic is None:
            topic = topics[name] = Topic(name, f"mavlink.{msg.get_type()}", "json",
                                         keep is None or keep(name),
                                         fields=(fields or {}).get(name))
        stamp = own if own is not None else last_now
        log_ns, publish_ns = int(wall_s * 1e9), int(stamp * 1e9) if stamp is not None else 0
        data = mavlink_json(msg) if topic.payloads is not None or sink is not None else None
        topic.append(log_ns, publish_ns, k, data if topic.payloads is not None else None,
                     (src[0], src, msg.get_seq()), msg)
        if sink is not None:
            sink(name, log_ns, publish_ns, decode(data))
        n = k + 1
    for topic in topics.values():
        topic.finish()
    bad_bytes, unknown, read_to = counts["bad_bytes"], counts["unknown"], counts["read_to"]
    notes = []
    if bad_bytes:
        notes.append(f"{bad_bytes} bytes of corrupt data skipped (frames that failed their "
                     "checksum, or garbage between records)")
    if unknown:
        # Without its dialect's CRC_EXTRA a frame of an unknown id cannot be checked: it is
        # another dialect's message or damaged bytes that happen to start like a frame.
        notes.append(f"{sum(unknown.values())} frames of a message id pymavlink's common "
                     f"does not define skipped ({', '.join(sorted(unknown)[:5])}): another "
                     "dialect's messages, or corrupt bytes read as a frame (their checksum "
                     "cannot be checked without the dialect)")
    complete = read_to == size
    stopped_at = None if complete else (
        f"the file ends inside a MAVLink frame at byte {read_to} of {size} (a log cut "
        "short; a record is its 8-byte stamp and a frame): the rest is lost")
    return RecoveredLog(path, topics, {}, complete, stopped_at, size, read_to, n,
                        format="tlog", vehicle=vehicle, notes=notes)


