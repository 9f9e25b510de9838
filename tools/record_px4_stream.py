"""Record what real PX4 SITL says on its onboard link, as facts a test can compare with.

Starts PX4 SITL (the SIH quadrotor, ``tools.px4_sitl``) on instance N, listens as a
companion computer would (udpin 127.0.0.1:14540+N; system 1, component 191, HEARTBEAT
at 1 Hz as MAV_TYPE_ONBOARD_CONTROLLER, TIMESYNC requests at 5 Hz) and records:

- the message types the autopilot (system N+1, component 1) streams, with their rates in
  the vehicle's clock and in wall time, over ``--seconds`` of wall time, disarmed on the
  ground once it is ready to arm;
- for each stamp field (``time_boot_ms``, ``time_usec``, ``time_unix_usec``) what it
  means, by measurement against the vehicle's clock (TIMESYNC's ``tc1``, fitted against
  the kernel's arrival stamps): ``boot_now`` (the vehicle's boot time within 0.1 s of its
  clock now), ``boot_sample`` (the boot time of a sample more than 0.1 s old),
  ``boot_event`` (the boot time of a past event: a stamp that does not move),
  ``utc`` (Unix time, within 5 s of the wall clock), ``zero`` (0: unknown);
- the parameters a companion reads, with their type, and that unknown names get no
  PARAM_VALUE (PX4 answers PARAM_ERROR); the COMMAND_ACK results of a few commands and
  AUTOPILOT_VERSION's capabilities; the mode sequence of arm -> OFFBOARD (setpoints at
  the current position) -> HOLD -> LAND -> disarmed, each step once a HEARTBEAT shows the
  one before; the mission protocol's answers for MISSION_REQUEST_LIST of types 0, 1, 2,
  an upload, download and clear of two rally points (mission_type 2) and the item counts
  each type allows; when HOME_POSITION's stamp moved.

What is kept is the facts, not the stream: a JSON file (``--out``) with PX4's commit and
licence note. ``--speed-factor 1,5`` (the default) records a run at each speed factor:
PX4 SITL's rates are in its own clock, so at 5x they are 5x in wall time. (PX4 SITL
above instance 9 sends its onboard link to 14549 until a companion speaks; this one
speaks first, so any instance works. The default, 30, keeps clear of the usual ones.)

The procedures (``facts``) take any ``Companion``: ``tests/test_px4_wire.py`` runs them
against our own vehicle, in process, and compares.

    python -m tools.record_px4_stream --out tests/data/px4_onboard_stream.json
"""

from __future__ import annotations

import argparse
import json
import math
import select
import socket
import statistics
import struct
import sys
import time
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path

from pymavlink.dialects.v20 import common as m

from planner.mavlink_dialect import plan_ids_dialect
from tools.px4_sitl import Px4SitlError, find_px4_sitl, start_px4

PX4_COMMIT = "02e73e3b6f4826a376d0805ee12e30b7538ada99"
COMPANION_SYSID, COMPANION_COMPID = 1, 191
#: the stamp fields whose meaning is recorded
STAMP_FIELDS = ("time_boot_ms", "time_usec", "time_unix_usec")
#: what a stamp's age (vehicle s) may be and still be "now"
NOW_AGE_S = 0.1
#: the parameters a companion reads (bridge.preflight, MAVSDK's action plugin)
PARAMS = ("MPC_TILTMAX_AIR", "MPC_XY_VEL_MAX", "MPC_THR_HOVER", "MPC_THR_MAX",
          "COM_OF_LOSS_T", "COM_DL_LOSS_T", "COM_OBC_LOSS_T", "COM_RC_LOSS_T",
          "MIS_TAKEOFF_ALT", "MAV_SYS_ID", "NAV_ACC_RAD", "MPC_XY_CRUISE")
#: names PX4 has not: no PARAM_VALUE comes back (MT_*, SIM_* are our vehicle's own)
UNKNOWN_PARAMS = ("MT_TILT_MAX_RAD", "SIM_SPEED_FACTOR", "NO_SUCH_PARAM")
#: a command id no MAVLink dialect defines
UNKNOWN_COMMAND = 42999
UNKNOWN_MESSAGE = 9999
#: messages PX4 sends that pymavlink 2.4.50's common does not define (MAVLink's ids)
UNKNOWN_NAMES = {8: "LINK_NODE_STATUS (8, development.xml)",
                 380: "TIME_ESTIMATE_TO_TARGET (380)", 410: "EVENT (410)",
                 411: "CURRENT_EVENT_SEQUENCE (411)", 436: "CURRENT_MODE (436)"}
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
SCM_TIMESTAMPNS = SO_TIMESTAMPNS


class _Writer:
    """pymavlink's MAVLink object writes through this to the vehicle's address."""

    def __init__(self, sock: socket.socket, remote: tuple[str, int]) -> None:
        self.sock, self.remote = sock, remote

    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.remote)


class Companion:
    """A companion computer on a vehicle's onboard link: heartbeats (1 Hz), TIMESYNC
    requests (5 Hz) and, while ``setpoint`` is set, a position setpoint stream (MAVSDK's
    type mask 2552 at 20 Hz of the vehicle's clock); every message from the autopilot
    (system ``sysid``, component 1) logged with its arrival on the companion's clock
    (``now``). ``UdpCompanion`` is the one on a socket; a test drives our own vehicle
    through the same procedures with one whose clock is the vehicle's."""

    def __init__(self, sysid: int, speed_factor: float) -> None:
        self.sysid = sysid
        self.speed = speed_factor
        #: (arrival on the companion's clock, message) of everything from the autopilot
        self.log: list[tuple[float, object]] = []
        self.others: dict[str, int] = defaultdict(int)
        #: COMMAND_LONGs the autopilot sent: "command -> target" and how many
        self.commands_to_us: dict[str, int] = defaultdict(int)
        #: (sent, received, vehicle boot s) of TIMESYNC round trips (companion's clock)
        self.syncs: list[tuple[float, float, float]] = []
        self._sync_sent: dict[int, float] = {}
        self._next_hb = -math.inf
        self._next_sync = -math.inf
        self.setpoint: tuple[float, float, float, float] | None = None
        self._next_sp = -math.inf
        self.statustexts: list[tuple[float, str]] = []
        self.mav = plan_ids_dialect().MAVLink(None, srcSystem=COMPANION_SYSID,
                                              srcComponent=COMPANION_COMPID)
        self.mav.robust_parsing = True

    # -- what a kind of companion provides ---------------------------------------------------

    def now(self) -> float:
        """The companion's clock (s)."""
        raise NotImplementedError

    def pump(self, seconds: float) -> None:
        """Receive (and send what is due) for ``seconds`` of the companion's clock."""
        raise NotImplementedError

    def wall_of(self, arrival: float) -> float:
        """The Unix time (s) of an arrival on the companion's clock."""
        return arrival

    def close(self) -> None:
        pass

    # -- clocks ---------------------------------------------------------------------------

    def vehicle_clock(self) -> tuple[float, float]:
        """(offset, rate): the vehicle's boot time (s) = offset + rate × the companion's
        clock, fitted to the quicker half of the TIMESYNC round trips."""
        syncs = sorted(self.syncs, key=lambda s: s[1] - s[0])
        best = syncs[:max(2, len(syncs) // 2)]
        if len(best) < 2:
            raise RuntimeError("too few TIMESYNC answers to fit the vehicle's clock")
        xs = [(a + b) / 2 for a, b, _ in best]
        ys = [v for _, _, v in best]
        x0 = statistics.fmean(xs)
        y0 = statistics.fmean(ys)
        sxx = sum((x - x0) ** 2 for x in xs)
        rate = sum((x - x0) * (y - y0) for x, y in zip(xs, ys, strict=True)) / sxx \
            if sxx > 0 else self.speed
        return y0 - rate * x0, rate

    # -- the wire ---------------------------------------------------------------------------

    def send(self, msg) -> None:
        self.mav.send(msg)

    def _due(self, now: float) -> None:
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            self.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_ONBOARD_CONTROLLER,
                                                  m.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  m.MAV_STATE_ACTIVE, 3))
        if now >= self._next_sync:
            self._next_sync = now + 0.2
            ts1 = int(now * 1e9)
            self._sync_sent[ts1] = now
            self.send(m.MAVLink_timesync_message(0, ts1))
        if self.setpoint is not None and now >= self._next_sp:
            self._next_sp = now + 1.0 / min(100.0, 20.0 * self.speed)
            n, e, d, yaw = self.setpoint
            self.send(m.MAVLink_set_position_target_local_ned_message(
                0, self.sysid, 1, m.MAV_FRAME_LOCAL_NED, 2552, n, e, d, 0, 0, 0, 0, 0, 0,
                yaw, 0))

    def _on(self, arrival: float, msg) -> None:
        if msg.get_type() == "BAD_DATA":
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type().startswith("UNKNOWN_"):   # not in pymavlink 2.4.50's common
            msg.px4_name = UNKNOWN_NAMES.get(int(msg.get_type()[8:]), msg.get_type())
            buf = msg.get_msgbuf()
            if src == (0, 0) and len(buf) > 6 and buf[0] == 0xFD:
                src = (buf[5], buf[6])
        elif msg.get_msgId() not in m.mavlink_map:   # EVENT ...: named as if unknown
            msg.px4_name = UNKNOWN_NAMES.get(msg.get_msgId(), msg.get_type())
        elif msg.get_type() == "COMMAND_LONG":
            self.commands_to_us[f"{msg.command} -> {msg.target_system}/"
                                f"{msg.target_component}"] += 1
        if src != (self.sysid, 1):
            self.others[f"{src[0]}/{src[1]} {msg.get_type()}"] += 1
            return
        self.log.append((arrival, msg))
        kind = msg.get_type()
        if kind == "TIMESYNC" and msg.tc1 != 0 and msg.ts1 in self._sync_sent:
            self.syncs.append((self._sync_sent.pop(msg.ts1), arrival, msg.tc1 / 1e9))
        elif kind == "STATUSTEXT":
            self.statustexts.append((arrival, msg.text))

    def wait(self, kind: str, timeout_s: float, cond=lambda msg: True, after: float = 0.0):
        """The first ``kind`` from the autopilot arriving after ``after`` that meets
        ``cond``, waiting up to ``timeout_s``; None if none came (the companion's clock)."""
        end = self.now() + timeout_s
        seen = 0
        while True:
            for i in range(seen, len(self.log)):
                arrival, msg = self.log[i]
                if arrival >= after and msg.get_type() == kind and cond(msg):
                    return msg
            seen = len(self.log)
            if self.now() >= end:
                return None
            self.pump(0.01)

    def wait_any(self, kinds: tuple[str, ...], timeout_s: float, after: float = 0.0,
                 from_index: int = 0):
        """The first message of one of ``kinds`` at or past log index ``from_index``
        arriving after ``after``, its log index in ``_index``; None if none came within
        ``timeout_s``."""
        end = self.now() + timeout_s
        seen = from_index
        while True:
            for i in range(seen, len(self.log)):
                arrival, msg = self.log[i]
                if arrival >= after and msg.get_type() in kinds:
                    msg._index = i
                    return msg
            seen = max(seen, len(self.log))
            if self.now() >= end:
                return None
            self.pump(0.01)

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0):
        """COMMAND_LONG to the autopilot, resent every 0.5 s until acknowledged; the
        COMMAND_ACK's result name, or None."""
        p = list(params) + [math.nan] * (7 - len(params))
        end = self.now() + timeout_s
        while self.now() < end:
            t0 = self.now()
            self.send(m.MAVLink_command_long_message(self.sysid, 1, cmd, 0, *p))
            ack = self.wait("COMMAND_ACK", 0.5, lambda a: a.command == cmd, after=t0)
            if ack is not None:
                return result_name(ack.result)
        return None


class UdpCompanion(Companion):
    """The companion of PX4 SITL instance N: udpin 127.0.0.1:14540+N (answering whoever
    sends, as a udpin client does), each datagram timed by the kernel's arrival stamp
    (CLOCK_REALTIME), the vehicle's clock by TIMESYNC."""

    def __init__(self, instance: int, speed_factor: float) -> None:
        super().__init__(instance + 1, speed_factor)
        self.instance = instance
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.sock.bind(("127.0.0.1", 14540 + instance))
        self.sock.setblocking(False)
        self.writer = _Writer(self.sock, ("127.0.0.1", 14580 + instance))
        self.mav.file = self.writer

    def now(self) -> float:
        return time.time()

    def pump(self, seconds: float) -> None:
        end = time.time() + seconds
        while True:
            now = time.time()
            self._due(now)
            if now >= end:
                return
            select.select([self.sock], [], [], min(0.01, end - now))
            self._receive()

    def _receive(self) -> None:
        while True:
            try:
                data, anc, _flags, addr = self.sock.recvmsg(65535, 64)
            except BlockingIOError:
                return
            arrival = time.time()
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == SCM_TIMESTAMPNS and len(payload) >= 16:
                    sec, nsec = struct.unpack("qq", payload[:16])
                    arrival = sec + nsec * 1e-9
            self.writer.remote = addr   # answer whoever sends, as a udpin client does
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - a frame we cannot parse is not a fact
                continue
            for msg in msgs:
                self._on(arrival, msg)

    def close(self) -> None:
        self.sock.close()


def result_name(result: int) -> str:
    return m.enums["MAV_RESULT"][result].name if result in m.enums["MAV_RESULT"] \
        else str(result)


def mission_result_name(result: int) -> str:
    enum = m.enums["MAV_MISSION_RESULT"]
    return enum[result].name if result in enum else str(result)


# -- what a stream's stamps mean --------------------------------------------------------


def stamp_seconds(field: str, value: int) -> float:
    return value / 1e3 if field == "time_boot_ms" else value / 1e6


def classify_stamp(samples: list[tuple[float, float, float]]) -> dict:
    """What a stamp field means, from ``(wall arrival s, vehicle now s, stamp s)``
    samples: zero, utc, boot_event, boot_now or boot_sample (module docstring), with the
    figures it was told by (ages in vehicle seconds)."""
    stamps = [s for _, _, s in samples]
    out: dict = {"samples": len(samples)}
    if all(s == 0 for s in stamps):
        out["class"] = "zero"
        return out
    if min(stamps) > 1e9:   # after 2001 in Unix seconds: not a boot time
        lag = [wall - s for wall, _, s in samples]
        out["wall_minus_stamp_s_median"] = round(statistics.median(lag), 4)
        out["class"] = "utc" if abs(statistics.median(lag)) < 5.0 else "unknown_large"
        return out
    ages = [now - s for _, now, s in samples]
    out["age_s_median"] = round(statistics.median(ages), 4)
    out["age_s_min"] = round(min(ages), 4)
    out["age_s_max"] = round(max(ages), 4)
    if len(set(stamps)) == 1 and len(samples) >= 2:
        out["class"] = "boot_event"
        out["stamp_s"] = round(stamps[0], 6)
    elif out["age_s_median"] <= NOW_AGE_S:
        out["class"] = "boot_now"
    else:
        out["class"] = "boot_sample"
    return out


def _kind(msg) -> str:
    kind = msg.get_type()
    if hasattr(msg, "px4_name"):
        return msg.px4_name
    if kind == "TIMESYNC":
        return "TIMESYNC (request)" if msg.tc1 == 0 else "TIMESYNC (answer)"
    return kind


def stream_facts(c: Companion, start: float, end: float) -> tuple[dict, dict]:
    """Rates per message type and the meaning of each stamp field, over the arrivals in
    [start, end) of the companion's clock."""
    offset, rate = c.vehicle_clock()
    span = end - start
    span_vehicle = span * rate
    counts: dict[str, int] = defaultdict(int)
    stamps: dict[str, list] = defaultdict(list)
    for arrival, msg in c.log:
        if not start <= arrival < end:
            continue
        kind = _kind(msg)
        counts[kind] += 1
        names = msg.get_fieldnames()
        for field in STAMP_FIELDS:
            if field in names:
                stamps[f"{kind}.{field}"].append(
                    (c.wall_of(arrival), offset + rate * arrival,
                     stamp_seconds(field, getattr(msg, field))))
    rates = {k: {"count": n, "hz_vehicle": round(n / span_vehicle, 3),
                 "hz_wall": round(n / span, 3)} for k, n in sorted(counts.items())}
    meanings = {k: classify_stamp(v) for k, v in sorted(stamps.items())}
    return rates, meanings


# -- the procedures ---------------------------------------------------------------------


def read_params(c: Companion) -> tuple[dict, dict]:
    known: dict = {}
    for name in PARAMS:
        value = None
        for _ in range(4):
            t0 = c.now()
            c.send(m.MAVLink_param_request_read_message(c.sysid, 1, name.encode(), -1))
            value = c.wait("PARAM_VALUE", 0.5, lambda p, n=name: _pname(p) == n, after=t0)
            if value is not None:
                break
        if value is None:
            known[name] = None
            continue
        kind = value.param_type
        raw = value.param_value
        if kind == m.MAV_PARAM_TYPE_INT32:
            raw = struct.unpack("<i", struct.pack("<f", raw))[0]
        known[name] = {"value": round(raw, 6) if isinstance(raw, float) else raw,
                       "param_type": kind,
                       "param_type_name": m.enums["MAV_PARAM_TYPE"][kind].name}
    unknown: dict = {}
    for name in UNKNOWN_PARAMS:
        t0 = c.now()
        for _ in range(3):
            c.send(m.MAVLink_param_request_read_message(c.sysid, 1, name.encode(), -1))
            c.pump(0.5)
        answer = c.wait("PARAM_VALUE", 0.5, lambda p, n=name: _pname(p) == n, after=t0)
        error = c.wait("PARAM_ERROR", 0.1, lambda p, n=name: _pname(p) == n, after=t0)
        unknown[name] = {"PARAM_VALUE": answer is not None,
                         "PARAM_ERROR": None if error is None else {
                             "error": error.error,
                             "error_name": m.enums["MAV_PARAM_ERROR"][error.error].name
                             if "MAV_PARAM_ERROR" in m.enums
                             and error.error in m.enums["MAV_PARAM_ERROR"] else None,
                             "param_index": error.param_index}}
    return known, unknown


def _pname(p) -> str:
    name = p.param_id
    if isinstance(name, bytes):
        name = name.decode("ascii", "replace")
    return name.rstrip("\x00")


def commands(c: Companion) -> dict:
    out: dict = {}
    t0 = c.now()
    out["REQUEST_MESSAGE(HOME_POSITION)"] = c.command(m.MAV_CMD_REQUEST_MESSAGE,
                                                      m.MAVLINK_MSG_ID_HOME_POSITION)
    out["REQUEST_MESSAGE(HOME_POSITION) sends HOME_POSITION"] = \
        c.wait("HOME_POSITION", 2.0, after=t0) is not None
    out["REQUEST_MESSAGE(AUTOPILOT_VERSION)"] = c.command(m.MAV_CMD_REQUEST_MESSAGE,
                                                          m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    out[f"REQUEST_MESSAGE({UNKNOWN_MESSAGE})"] = c.command(m.MAV_CMD_REQUEST_MESSAGE,
                                                           UNKNOWN_MESSAGE)
    out["SET_MESSAGE_INTERVAL(EXTENDED_SYS_STATE, 1 s)"] = c.command(
        m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1e6)
    out[f"SET_MESSAGE_INTERVAL({UNKNOWN_MESSAGE}, 1 s)"] = c.command(
        m.MAV_CMD_SET_MESSAGE_INTERVAL, UNKNOWN_MESSAGE, 1e6)
    out[f"unknown command {UNKNOWN_COMMAND}"] = c.command(UNKNOWN_COMMAND)
    return out


def autopilot_version(c: Companion) -> dict:
    msg = c.wait("AUTOPILOT_VERSION", 3.0)
    if msg is None:
        return {}
    caps = msg.capabilities
    names = [e.name for v, e in sorted(m.enums["MAV_PROTOCOL_CAPABILITY"].items())
             if v and caps & v and e.name != "MAV_PROTOCOL_CAPABILITY_ENUM_END"]
    return {"capabilities": caps, "capability_names": names,
            "flight_sw_version": f"0x{msg.flight_sw_version:08X}"}


def _download_list(c: Companion, mission_type: int, ack: bool) -> dict | None:
    t0 = c.now()
    c.send(m.MAVLink_mission_request_list_message(c.sysid, 1, mission_type))
    count = c.wait("MISSION_COUNT", 2.0, lambda x: x.mission_type == mission_type, after=t0)
    nack = None if count else c.wait("MISSION_ACK", 0.5, after=t0)
    if ack and count is not None and count.count == 0:
        c.send(m.MAVLink_mission_ack_message(c.sysid, 1, m.MAV_MISSION_ACCEPTED, mission_type))
        c.pump(0.2)
    return _count_fact(count, nack)


def _upload(c: Companion, mission_type: int, items: list[tuple[int, int, float]]) -> dict:
    """Upload ``items`` (lat, lon 1e7, alt m) as NAV_RALLY_POINTs; what came back."""
    upload: dict = {"requests": []}
    t0 = c.now()
    index = len(c.log)
    c.send(c.mav.mission_count_encode(c.sysid, 1, len(items), mission_type))
    ack = None
    for _ in range(len(items) + 1):
        req = c.wait_any(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 3.0,
                         after=t0, from_index=index)
        if req is None:
            break
        index = req._index + 1
        if req.get_type() == "MISSION_ACK":
            ack = req
            break
        upload["requests"].append({"message": req.get_type(), "seq": req.seq,
                                   "mission_type": req.mission_type})
        la, lo, alt = items[req.seq]
        c.send(m.MAVLink_mission_item_int_message(
            c.sysid, 1, req.seq, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_NAV_RALLY_POINT,
            0, 0, 0, 0, 0, 0, la, lo, alt, mission_type))
    upload["ack"] = None if ack is None else {
        "type": mission_result_name(ack.type), "mission_type": ack.mission_type,
        "opaque_id_nonzero": bool(getattr(ack, "opaque_id", 0))}
    upload["_opaque_id"] = getattr(ack, "opaque_id", 0) if ack is not None else 0
    return upload


def missions(c: Companion) -> dict:
    out: dict = {}
    for mission_type in (0, 1, 2):
        out[f"MISSION_REQUEST_LIST type {mission_type}"] = _download_list(c, mission_type, False)
    home = c.wait("HOME_POSITION", 3.0)
    lat, lon = (home.latitude, home.longitude) if home else (473977420, 85455940)
    points = [(lat + 900, lon, 15.0), (lat, lon + 1300, 20.0)]
    # PX4 holds a download (an empty one too) open until the client's MISSION_ACK: an
    # upload right after the empty download above, without that ACK, finds it busy.
    early = _upload(c, 2, points)
    early.pop("_opaque_id")
    out["upload 2 RALLY points right after an empty download, no MISSION_ACK sent"] = early
    c.send(m.MAVLink_mission_ack_message(c.sysid, 1, m.MAV_MISSION_ACCEPTED, 2))
    c.pump(0.3)
    upload = _upload(c, 2, points)
    opaque = upload.pop("_opaque_id")
    out["upload 2 RALLY points"] = upload
    t1 = c.now()
    cur = c.wait("MISSION_CURRENT", 3.0, after=t1)
    if cur is not None:
        fact = {f: getattr(cur, f, None) for f in ("seq", "total", "mission_state",
                                                    "mission_mode")}
        for f in ("mission_id", "fence_id", "rally_points_id"):
            fact[f"{f}_nonzero"] = bool(getattr(cur, f, 0))
        fact["rally_points_id_is_the_ack_opaque_id"] = \
            bool(opaque) and getattr(cur, "rally_points_id", 0) == opaque
        out["MISSION_CURRENT after the rally upload"] = fact
    t0 = c.now()
    c.send(m.MAVLink_mission_request_list_message(c.sysid, 1, 2))
    count = c.wait("MISSION_COUNT", 2.0, lambda x: x.mission_type == 2, after=t0)
    items = []
    if count is not None:
        for seq in range(count.count):
            t0 = c.now()
            c.send(m.MAVLink_mission_request_int_message(c.sysid, 1, seq, 2))
            item = c.wait("MISSION_ITEM_INT", 2.0, lambda x, s=seq: x.seq == s, after=t0)
            if item is None:
                break
            items.append({"seq": item.seq, "frame": item.frame, "command": item.command,
                          "current": item.current, "autocontinue": item.autocontinue,
                          "mission_type": item.mission_type,
                          "position_as_sent": [item.x, item.y, round(item.z, 3)]
                          == [points[seq][0], points[seq][1], round(points[seq][2], 3)]})
        c.send(m.MAVLink_mission_ack_message(c.sysid, 1, m.MAV_MISSION_ACCEPTED, 2))
        c.pump(0.2)
    fact = _count_fact(count, None)
    if fact is not None:
        fact["opaque_id_is_the_upload_ack_opaque_id"] = \
            bool(opaque) and getattr(count, "opaque_id", 0) == opaque
    out["download RALLY"] = {"count": fact, "items": items}
    t0 = c.now()
    c.send(m.MAVLink_mission_clear_all_message(c.sysid, 1, 2))
    ack = c.wait("MISSION_ACK", 2.0, lambda x: x.mission_type == 2, after=t0)
    out["MISSION_CLEAR_ALL type 2"] = None if ack is None else mission_result_name(ack.type)
    out["MISSION_REQUEST_LIST type 2 after the clear"] = _download_list(c, 2, True)
    t1 = c.now()
    cur = c.wait("MISSION_CURRENT", 3.0, after=t1)
    if cur is not None:
        out["MISSION_CURRENT rally_points_id after the clear (nonzero)"] = \
            bool(getattr(cur, "rally_points_id", 0))
    out["MISSION_COUNT limits"] = count_limits(c)
    return out


def count_limits(c: Companion) -> dict:
    """How many items of each type an upload may announce: the answer to MISSION_COUNT
    at and past PX4's limits (an upload that starts is cancelled at once)."""
    out: dict = {}
    for mission_type, count in ((1, 64), (1, 65), (2, 32), (2, 33)):
        t0 = c.now()
        index = len(c.log)
        c.send(c.mav.mission_count_encode(c.sysid, 1, count, mission_type))
        ans = c.wait_any(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 2.0,
                         after=t0, from_index=index)
        if ans is None:
            fact = None
        elif ans.get_type() == "MISSION_ACK":
            fact = mission_result_name(ans.type)
        else:
            fact = f"{ans.get_type()} seq {ans.seq} (upload started)"
            c.send(m.MAVLink_mission_ack_message(c.sysid, 1, m.MAV_MISSION_OPERATION_CANCELLED,
                                                 mission_type))
            c.pump(0.3)
        out[f"type {mission_type} count {count}"] = fact
    return out


def _count_fact(count, ack) -> dict | None:
    if count is not None:
        return {"answer": "MISSION_COUNT", "count": count.count,
                "mission_type": count.mission_type,
                "opaque_id_nonzero": bool(getattr(count, "opaque_id", 0))}
    if ack is not None:
        return {"answer": "MISSION_ACK", "type": mission_result_name(ack.type),
                "mission_type": ack.mission_type}
    return None


def mode_sequence(c: Companion) -> dict:
    """Arm, OFFBOARD on a setpoint stream at the current position, HOLD, LAND, until it
    disarms, each step once a HEARTBEAT shows the one before; the HEARTBEAT states
    (custom_mode, armed, base_mode, system_status) in order, the ACKs, and the rate of
    POSITION_TARGET_LOCAL_NED in OFFBOARD."""
    hold, offboard, land = 4 << 16 | 3 << 24, 6 << 16, 4 << 16 | 6 << 24
    armed = m.MAV_MODE_FLAG_SAFETY_ARMED
    c.pump(1.5)
    t_start = c.now() - 1.2   # the state before arming: a heartbeat or two
    acks: dict = {}
    pos = c.wait("LOCAL_POSITION_NED", 2.0)
    att = c.wait("ATTITUDE", 2.0)
    acks["arm"] = c.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.wait("HEARTBEAT", 5.0, lambda h: h.base_mode & armed, after=c.now())
    c.setpoint = (pos.x, pos.y, pos.z, att.yaw)
    c.pump(0.3)
    acks["DO_SET_MODE OFFBOARD (1,6,0)"] = c.command(m.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    c.wait("HEARTBEAT", 5.0, lambda h: h.custom_mode == offboard, after=c.now())
    t_off = c.now()
    c.pump(1.0)
    offset, rate = c.vehicle_clock()
    targets = sum(1 for a, msg in c.log if a >= t_off
                  and msg.get_type() == "POSITION_TARGET_LOCAL_NED")
    target_hz = round(targets / ((c.now() - t_off) * rate), 2)
    acks["DO_SET_MODE HOLD (1,4,3)"] = c.command(m.MAV_CMD_DO_SET_MODE, 1, 4, 3)
    c.setpoint = None
    c.wait("HEARTBEAT", 5.0, lambda h: h.custom_mode == hold, after=c.now())
    c.pump(1.0)
    acks["NAV_LAND"] = c.command(m.MAV_CMD_NAV_LAND)
    c.wait("HEARTBEAT", 5.0, lambda h: h.custom_mode == land, after=c.now())
    disarmed = c.wait("HEARTBEAT", 30.0 / c.speed + 5.0,
                      lambda h: not h.base_mode & armed, after=c.now())
    c.pump(2.0)
    offset, rate = c.vehicle_clock()
    states: list[dict] = []
    for arrival, msg in c.log:
        if arrival < t_start or msg.get_type() != "HEARTBEAT":
            continue
        state = {"custom_mode": msg.custom_mode, "armed": bool(msg.base_mode & 128),
                 "base_mode": msg.base_mode, "system_status": msg.system_status}
        if not states or {k: v for k, v in states[-1].items() if k != "t_vehicle_s"} != state:
            states.append({**state, "t_vehicle_s": round(offset + rate * arrival, 2)})
    t0 = states[0]["t_vehicle_s"] if states else 0.0
    for s in states:
        s["t_vehicle_s"] = round(s["t_vehicle_s"] - t0, 2)
    texts = [t for a, t in c.statustexts if a >= t_start]
    return {"acks": acks, "heartbeat_states": states, "disarmed_by_itself": disarmed is not None,
            "POSITION_TARGET_LOCAL_NED_hz_in_offboard": target_hz, "statustexts": texts}


def home_changes(c: Companion) -> list[dict]:
    """Each HOME_POSITION that differs from the one before (its stamp or position), with
    the vehicle time it first came and whether the vehicle was armed then."""
    offset, rate = c.vehicle_clock()
    out: list[dict] = []
    last = None
    armed = False
    for arrival, msg in c.log:
        if msg.get_type() == "HEARTBEAT":
            armed = bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
        if msg.get_type() != "HOME_POSITION":
            continue
        key = (msg.time_usec, msg.latitude, msg.longitude, msg.altitude)
        if key != last:
            out.append({"t_vehicle_s": round(offset + rate * arrival, 2),
                        "time_usec_s": round(msg.time_usec / 1e6, 3), "armed": armed,
                        "local_xyz_m": [round(msg.x, 3), round(msg.y, 3), round(msg.z, 3)]})
            last = key
    return out


def wait_ready(c: Companion, timeout_s: float = 60.0) -> None:
    """Until the vehicle is ready to arm (SYS_STATUS pre-arm check) and has set home."""
    if c.wait("HEARTBEAT", 20.0) is None:
        raise RuntimeError("no HEARTBEAT from the vehicle")
    ready = c.wait("SYS_STATUS", timeout_s, lambda s: s.onboard_control_sensors_health
                   & m.MAV_SYS_STATUS_PREARM_CHECK)
    home = c.wait("HOME_POSITION", timeout_s)
    if ready is None or home is None:
        raise RuntimeError("the vehicle never became ready to arm")


def facts(c: Companion, seconds: float) -> dict:
    """Everything this module records, of a vehicle ready to arm on ``c``: the stream
    over ``seconds`` (the companion's clock), then the parameters, commands, missions
    and the mode sequence, in that order."""
    c.pump(2.0)
    start = c.now()
    c.pump(seconds)
    end = c.now()
    rate = c.vehicle_clock()[1]
    rates, meanings = stream_facts(c, start, end)
    run: dict = {
        "speed_factor": c.speed, "system_id": c.sysid,
        "record_wall_s": round(end - start, 3),
        "record_vehicle_s": round((end - start) * rate, 3),
        "vehicle_s_per_wall_s": round(rate, 4),
        "messages": rates, "stamps": meanings,
    }
    run["params"], run["unknown_params"] = read_params(c)
    run["commands"] = commands(c)
    run["autopilot_version"] = autopilot_version(c)
    run["missions"] = missions(c)
    run["modes"] = mode_sequence(c)
    seen_later = sorted({_kind(msg) for a, msg in c.log if a >= end} - set(rates))
    run["messages_seen_only_later"] = seen_later
    run["other_components"] = dict(sorted(c.others.items()))
    run["commands_from_the_autopilot"] = dict(sorted(c.commands_to_us.items()))
    run["home_position_changes"] = home_changes(c)
    return run


def record(instance: int, speed_factor: float, seconds: float) -> dict:
    """Start PX4 SITL instance ``instance`` at ``speed_factor`` and record ``facts``."""
    px4 = start_px4(instance=instance, speed_factor=None if speed_factor == 1 else speed_factor)
    c = None
    try:
        c = UdpCompanion(instance, speed_factor)
        wait_ready(c)
        return {"instance": instance, **facts(c, seconds)}
    finally:
        if c is not None:
            c.close()
        px4.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.record_px4_stream",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("tests/data/px4_onboard_stream.json"))
    parser.add_argument("--instance", "-i", type=int, default=30)
    parser.add_argument("--speed-factor", default="1,5",
                        help="comma-separated speed factors, one run each (default 1,5)")
    parser.add_argument("--seconds", type=float, default=15.0,
                        help="wall seconds of stream recorded per run (default 15)")
    args = parser.parse_args(argv)
    source = find_px4_sitl()
    if source is None:
        print("record_px4_stream: PX4 SITL not found (MINTIME_PX4_SITL)", file=sys.stderr)
        return 2
    runs = {}
    for text in args.speed_factor.split(","):
        factor = float(text)
        print(f"recording PX4 SITL instance {args.instance} at {factor:g}x ...", flush=True)
        try:
            runs[f"{factor:g}x"] = record(args.instance, factor, args.seconds)
        except (Px4SitlError, RuntimeError) as exc:
            print(f"record_px4_stream: {exc}", file=sys.stderr)
            return 1
    facts = {
        "what": "facts of PX4 SITL's onboard MAVLink link, recorded by "
                "python -m tools.record_px4_stream (not the raw stream)",
        "firmware": {"project": "PX4-Autopilot", "commit": PX4_COMMIT,
                     "airframe": "SIH quadrotor (PX4_SYS_AUTOSTART=10040, sihsim_quadx)",
                     "licence": "BSD 3-Clause, PX4 Development Team: tests/data/LICENSE-px4.md"},
        "recorded_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "companion": {"system_id": COMPANION_SYSID, "component_id": COMPANION_COMPID,
                      "heartbeat": "1 Hz, MAV_TYPE_ONBOARD_CONTROLLER",
                      "timesync_requests_hz": 5},
        "stamp_classes": {
            "boot_now": f"boot time within {NOW_AGE_S} s of the vehicle's clock now",
            "boot_sample": f"boot time of a sample more than {NOW_AGE_S} s old",
            "boot_event": "boot time of a past event (the stamp does not move)",
            "utc": "Unix time (within 5 s of the wall clock)",
            "zero": "0: unknown"},
        "rates_note": "hz_vehicle counts per second of the vehicle's own clock (TIMESYNC), "
                      "hz_wall per wall second; PX4 SITL's rates are in its own clock, so at "
                      "a speed factor F hz_wall is about F times hz_vehicle",
        "runs": runs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(facts, indent=1) + "\n")
    licence = args.out.parent / "LICENSE-px4.md"
    if not licence.exists():
        licence.write_text((source / "LICENSE").read_text())
    print(f"wrote {args.out}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
