"""The MAVLink vehicle: a ``Simulation`` served over UDP with PX4 SITL conventions.

One thread, one loop: step the simulation to where the wall clock × ``speedup`` says
it should be, send the telemetry that fell due on the simulation clock, read and
handle whatever arrived, sleep in ``select`` until the next tick (or a little longer
at high speed-ups, ``MIN_SLEEP_WALL_S``). Clients can neither
block nor slow it: sockets are non-blocking, input per poll is bounded, and a handler
that fails on a strange message drops that message, never the loop.

Ports for instance N (``docs/mavlink.md``, Ports and ids): the API/offboard link binds
127.0.0.1:14580+N and first sends to 14540+N; the GCS link binds 18570+N and first
sends to 14550. Each then answers whoever spoke last. The system id is N+1, as PX4
SITL's (``MAV_SYS_ID``); what differs from PX4 SITL on the wire is in
``docs/px4-wire.md``.
"""

from __future__ import annotations

import math
import select
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as m

from planner.geodetic import Home
from sim.mavlink import telemetry
from sim.mavlink.commands import Command, handle_command
from sim.mavlink.link import DROP_KINDS, DropCounters, MavlinkLink, UdpLink
from sim.mavlink.mission_protocol import MESSAGE_IDS as MISSION_MESSAGE_IDS
from sim.mavlink.mission_protocol import MissionProtocol
from sim.mavlink.offboard import SetpointError, decode_global, decode_local
from sim.mavlink.parameters import MAV_PARAM_TYPE_REAL32, ParamTable
from sim.mavlink.vehicle_params import build_param_table
from sim.simulation import Simulation

#: the system id of instance 0 (PX4 SITL instance N is system N+1: ``ServerConfig.system_id``)
SYSTEM_ID = 1
COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1: MAVSDK only accepts an autopilot on 1
API_BIND, API_REMOTE, GCS_BIND, GCS_REMOTE = 14580, 14540, 18570, 14550
MAX_BATCH_S = 0.01         # simulated seconds stepped between two input polls (setpoint latency)
#: Longest wall time a queued message waits for more to share its datagram. A sendto is
#: a system call, and one that wakes a client blocked in select costs more than one
#: nobody waits for (the wake-up; ``benchmarks/bench_sim.py --micro`` measures both); the
#: vehicle at 50x made 60 datagrams a simulated second. The hold is never slept through:
#: a loop about to sleep past it flushes first, so below ~2x, where one tick takes
#: longer, everything still leaves in the loop pass that made it.
OUTPUT_HOLD_WALL_S = 0.001
#: Shortest sleep of a loop that is ahead of the clock, in wall time. Above 1x a tick
#: falls due every few hundred µs or less, and a loop that slept until the next one woke
#: up to 500 times a simulated second, each wake-up costing CPU (a timer, a context
#: switch, cold caches; ``benchmarks/bench_sim.py --micro`` measures a short sleep's). Never
#: longer than one input batch (MAX_BATCH_S of simulated time), so a sleep puts the
#: simulation at most one batch behind, which it then steps at once; input still wakes
#: the loop at once.
MIN_SLEEP_WALL_S = 0.002
MAX_SLEEP_WALL_S = 0.05    # longest sleep between two looks at should_stop()
LOAD_WINDOW_WALL_S = 1.0   # the loop's busy share (SYS_STATUS.load) is measured over this
LAG_REPORT_WALL_S = 5.0    # at most one "behind real time" STATUSTEXT per this much wall time
SEVERITY = {"critical": m.MAV_SEVERITY_CRITICAL, "warning": m.MAV_SEVERITY_WARNING,
            "info": m.MAV_SEVERITY_INFO}
FTP_NAK, FTP_ACK, FTP_FILE_NOT_FOUND = 129, 128, 10


def min_sleep_s(speedup: float) -> float:
    """The loop's shortest sleep at ``speedup`` (wall s): ``MIN_SLEEP_WALL_S``, or less if
    that would owe the simulation more than one input batch (``MAX_BATCH_S`` simulated)."""
    return min(MIN_SLEEP_WALL_S, MAX_BATCH_S / speedup)


def sleep_plan(now: float, due: float, caught_up: bool, hold_until: float | None,
               min_sleep: float) -> tuple[float | None, bool]:
    """What the loop does between two passes: ``(sleep_s, flush_first)``, in wall seconds.

    It sleeps (``sleep_s``; None: it goes on at once) only when it has stepped every tick
    due (``caught_up``) and the next one falls ``due`` after ``now``: until then, but at
    least ``min_sleep`` and at most ``MAX_SLEEP_WALL_S``. The queued output leaves first
    once it has waited its hold (``hold_until``) or if the sleep would end past it.
    """
    wait = due - now
    sleep_s = min(max(wait, min_sleep), MAX_SLEEP_WALL_S) if caught_up and wait > 0 else None
    flush = hold_until is not None and (
        now >= hold_until or (sleep_s is not None and now + sleep_s >= hold_until))
    return sleep_s, flush


@dataclass(frozen=True)
class ServerConfig:
    """Addressing and pacing. Ports default to PX4 SITL's for ``instance``; 0 = any free."""

    instance: int = 0
    speedup: float = 1.0
    home: Home = Home()
    signing_key: bytes | None = None
    api_port: int | None = None
    api_remote_port: int | None = None
    gcs_port: int | None = None
    gcs_remote_port: int | None = None
    gcs: bool = True
    #: SYSTEM_TIME's Unix time: None, the wall clock (as PX4 SITL, whose Unix time runs
    #: at the wall's rate at any speed factor); a number, the Unix time (µs) at simulation
    #: time 0, the clock then running with the simulation's. A lockstep flight fixes it,
    #: so that its messages repeat exactly.
    unix_epoch_us: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speedup) and 0.01 <= self.speedup <= 10_000):
            raise ValueError(f"speedup must be in 0.01..10000, got {self.speedup}")
        if not 0 <= self.instance <= 99:
            raise ValueError(f"instance must be in 0..99, got {self.instance}")

    @property
    def system_id(self) -> int:
        """MAVLink system id: N+1 on instance N, as PX4 SITL (``MAV_SYS_ID``)."""
        return self.instance + 1


class _Stream:
    __slots__ = ("builder", "interval_us", "default_us", "next_us")

    def __init__(self, builder, hz: float) -> None:
        self.builder = builder
        self.default_us = int(1e6 / hz) if hz > 0 else -1
        self.interval_us = self.default_us
        self.next_us = 0


class VehicleServer:
    """A simulated PX4-flavoured vehicle on UDP loopback (or on the ``links`` given:
    in-memory links for lockstep, the first the API link; the ports are then unused)."""

    def __init__(self, sim: Simulation, config: ServerConfig | None = None,
                 links: list[MavlinkLink] | None = None) -> None:
        self.sim = sim
        self.config = cfg = config or ServerConfig()
        #: what it answers to and sends as: the instance's (N+1), or the given links'
        self.system_id = links[0].encoder.srcSystem if links else cfg.system_id
        self.home = cfg.home
        if links:
            self.api, self.links = links[0], list(links)
        else:
            self._udp_links(cfg)
        self._poller = select.poll()
        self._in_memory = [lk for lk in self.links if lk.sock is None]
        self._polled = len(self._in_memory) < len(self.links)   # any socket to poll
        for link in self.links:
            if link.sock is not None:
                self._poller.register(link.sock, select.POLLIN)
        self.streams = {link.name: {mid: _Stream(b, api_hz if link.name == "api" else gcs_hz)
                                    for mid, (b, api_hz, gcs_hz) in telemetry.STREAMS.items()}
                        for link in self.links}
        self.params: ParamTable = build_param_table(self)
        self.missions = MissionProtocol(self)
        self.unix_epoch_us = cfg.unix_epoch_us
        self.load = 0.0
        self.lag_s = 0.0
        self.running = False
        self._events_sent = 0
        self._next_due_tick = 0  # first tick at which a telemetry stream can be due
        self._pending_replies: list = []
        self.telemetry_errors = DropCounters()
        #: optional callback(server) after every physics tick, in the loop's thread: what
        #: watches the vehicle in the same process (a viewer of its state); it must return
        #: at once, and it costs the loop nothing while None
        self.observer: Callable[[VehicleServer], None] | None = None

    def _udp_links(self, cfg: ServerConfig) -> None:
        n = cfg.instance
        self.api = UdpLink("api", API_BIND + n if cfg.api_port is None else cfg.api_port,
                           API_REMOTE + n if cfg.api_remote_port is None else cfg.api_remote_port,
                           self.system_id, COMPONENT_ID, cfg.signing_key)
        self.links = [self.api]
        if cfg.gcs:
            self.gcs = UdpLink("gcs", GCS_BIND + n if cfg.gcs_port is None else cfg.gcs_port,
                               GCS_REMOTE if cfg.gcs_remote_port is None else cfg.gcs_remote_port,
                               self.system_id, COMPONENT_ID, cfg.signing_key)
            self.links.append(self.gcs)

    # -- clocks -------------------------------------------------------------------------

    @property
    def time_usec(self) -> int:
        return self.sim.time_us

    @property
    def time_boot_ms(self) -> int:
        return self.sim.time_us // 1000

    @property
    def unix_time_usec(self) -> int:
        """SYSTEM_TIME's Unix time (µs): the wall clock, as PX4 SITL's (which runs at the
        wall's rate whatever the speed factor), or with a fixed epoch (lockstep) the epoch
        plus simulation time."""
        if self.unix_epoch_us is None:
            return time.time_ns() // 1000
        return self.unix_epoch_us + self.sim.time_us

    # -- state the telemetry reports ----------------------------------------------------

    def prearm_ok(self) -> bool:
        st = self.sim.vehicle.status
        return self.sim.ekf.estimate().healthy and (st.armed or st.landed)

    def battery_remaining_pct(self) -> int:
        return max(0, 100 - int(self.sim.t_s / 12.0))  # a 20-minute battery

    def test_ratios(self) -> dict[str, float]:
        """Largest innovation test ratio of each kind's latest fusion (ESTIMATOR_STATUS)."""
        out = {}
        ekf = self.sim.ekf
        fix, baro, mag = (ekf.innovation(k) for k in ("position", "baro", "mag"))
        if fix is not None:
            r = fix.test_ratio
            out["pos_horiz"] = max(r[0], r[1])
            out["pos_vert"] = r[2]
            if len(r) >= 6:
                out["vel"] = max(r[3:6])
        if baro is not None:
            out["pos_vert"] = max(out.get("pos_vert", 0.0), *baro.test_ratio)
        if mag is not None:
            out["mag"] = max(mag.test_ratio)
        return out

    def drop_summary(self) -> dict[str, int]:
        out = dict.fromkeys(DROP_KINDS, 0)
        for link in self.links:
            for kind, count in link.drops.items():
                out[kind] = out.get(kind, 0) + count
        return out

    def total_drops(self) -> int:
        return sum(v for k, v in self.drop_summary().items() if k != "send_error")

    # -- sending ------------------------------------------------------------------------

    def _send_all(self, msg) -> None:
        for link in self.links:
            link.send(msg)

    def statustext(self, text: str, severity: int = m.MAV_SEVERITY_INFO) -> None:
        self._send_all(m.MAVLink_statustext_message(severity, text[:50].encode("ascii",
                                                                              "replace")))

    def _drop(self, link: MavlinkLink, kind: str, detail: str = "") -> None:
        if link.drops.add(kind):
            self.statustext(f"dropped {kind}" + (f": {detail}" if detail else ""),
                            m.MAV_SEVERITY_WARNING)

    def _telemetry_due(self) -> None:
        if self.sim.tick < self._next_due_tick:
            return
        now = self.sim.time_us
        nxt = now + 1_000_000
        for link in self.links:
            for stream in self.streams[link.name].values():
                if stream.interval_us <= 0:
                    continue
                if now >= stream.next_us:
                    self._send_built(link, stream.builder)
                    # Keep the phase, but never send a burst to catch up.
                    stream.next_us = max(stream.next_us + stream.interval_us, now + 1)
                nxt = min(nxt, stream.next_us)
        # The first tick whose time_us (tick·10⁶ // rate) reaches nxt.
        rate = self.sim.config.physics_rate_hz
        self._next_due_tick = -(-nxt * rate // 1_000_000)

    def _send_built(self, link: MavlinkLink, builder) -> None:
        """Build one telemetry message and send it; a failing builder is reported once."""
        try:
            msg = builder(self)
        except Exception as exc:  # noqa: BLE001 - telemetry never stops the vehicle
            name = getattr(builder, "__name__", "?")
            if self.telemetry_errors.add(name):
                print(f"mintime sim: telemetry {name} failed: {exc!r}", file=sys.stderr)
            return
        if msg is not None:
            link.send(msg)

    def _flush_events(self) -> None:
        events = self.sim.vehicle.events
        while self._events_sent < len(events):
            ev = events[self._events_sent]
            self.statustext(ev.text, SEVERITY.get(ev.severity, m.MAV_SEVERITY_INFO))
            self._events_sent += 1

    # -- commands the command layer calls back ------------------------------------------

    def set_message_interval(self, link: MavlinkLink, msg_id: float, interval_us: float):
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            return m.MAV_RESULT_DENIED, "SET_MESSAGE_INTERVAL: parameters not finite"
        stream = self.streams[link.name].get(int(msg_id))
        if stream is None:   # PX4 SITL answers FAILED (docs/px4-wire.md)
            return m.MAV_RESULT_FAILED, f"SET_MESSAGE_INTERVAL: message {int(msg_id)} unknown"
        if interval_us == 0:
            stream.interval_us = stream.default_us
        elif interval_us < 0:
            stream.interval_us = -1
        else:
            stream.interval_us = max(1000, int(interval_us))  # at most 1 kHz
        stream.next_us = self.sim.time_us
        self._next_due_tick = 0
        return m.MAV_RESULT_ACCEPTED, ""

    def request_message(self, link: MavlinkLink, msg_id: float):
        if not math.isfinite(msg_id):
            return m.MAV_RESULT_DENIED, "REQUEST_MESSAGE: message id not finite"
        mid = int(msg_id)
        builder = telemetry.ON_REQUEST.get(mid)
        if builder is None and mid in telemetry.STREAMS:
            builder = telemetry.STREAMS[mid][0]
        if builder is None:
            return m.MAV_RESULT_DENIED, f"REQUEST_MESSAGE: message {mid} unknown"
        self._pending_replies.append((link, builder))
        return m.MAV_RESULT_ACCEPTED, ""

    # -- receiving ----------------------------------------------------------------------

    def _poll(self) -> None:
        # Which sockets have input, in one poll(2): most loop passes have none, and a
        # recvfrom that fails with EAGAIN costs a raised exception per link.
        ready = self._poller.poll(0) if self._polled else ()
        if not ready and not self._in_memory:
            return
        fds = {fd for fd, _ in ready}
        for link in self.links:
            if link.sock is None:
                if not link.has_input:
                    continue
            elif link.sock.fileno() not in fds:
                continue
            for msg, _addr in link.receive():
                self._pending_replies = []
                try:
                    self._handle(link, msg)
                except Exception as exc:  # noqa: BLE001 - one bad message never stops us
                    self._drop(link, "malformed", f"{msg.get_type()}: {exc}"[:40])
                for rlink, builder in self._pending_replies:
                    self._send_built(rlink, builder)

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if tc == m.MAV_COMP_ID_MISSIONPLANNER and msg.get_msgId() in MISSION_MESSAGE_IDS:
            tc = COMPONENT_ID  # PX4 takes mission messages addressed to the mission planner
        return ts in (0, self.system_id) and tc in (0, COMPONENT_ID)

    def _handle(self, link: MavlinkLink, msg) -> None:
        mid = msg.get_msgId()
        if mid in (m.MAVLINK_MSG_ID_HEARTBEAT, m.MAVLINK_MSG_ID_REQUEST_DATA_STREAM,
                   m.MAVLINK_MSG_ID_RADIO_STATUS, m.MAVLINK_MSG_ID_SYSTEM_TIME):
            return
        if not self._for_us(msg):
            link.drops.add("wrong_target")  # silently: another vehicle's traffic
            return
        handler = self._HANDLERS.get(mid)
        if handler is not None:
            handler(self, link, msg)

    def _on_command(self, link: MavlinkLink, msg) -> None:
        cmd = Command.from_long(msg) if msg.get_msgId() == m.MAVLINK_MSG_ID_COMMAND_LONG \
            else Command.from_int(msg)
        result, reason = handle_command(self, link, cmd)
        if reason and result != m.MAV_RESULT_ACCEPTED:
            link.drops.add("rejected_command")
        link.send(m.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.source_system,
                                                cmd.source_component))
        self._flush_events()

    def _on_setpoint(self, link: MavlinkLink, msg) -> None:
        est = self.sim.ekf.estimate()
        try:
            if msg.get_msgId() == m.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
                sp = decode_local(msg, est.pos_ned_m, est.psi_rad)
            else:
                sp = decode_global(msg, self.home)
        except SetpointError as exc:
            self._drop(link, "rejected_setpoint", str(exc)[:35])
            return
        res = self.sim.vehicle.set_offboard_setpoint(sp, self.sim.t_s)
        if not res.accepted:
            self._drop(link, "rejected_setpoint", res.reason[:35])

    def _send_param(self, link: MavlinkLink, i: int) -> None:
        link.send(m.MAVLink_param_value_message(*self.params.wire_value(i)))

    def _on_param_request_read(self, link: MavlinkLink, msg) -> None:
        name = msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) \
            else str(msg.param_id)
        name = name.rstrip("\x00")
        if msg.param_index >= 0:
            i = msg.param_index if msg.param_index < len(self.params) else None
        else:
            i = self.params.index_of(name)
        if i is not None:
            self._send_param(link, i)
        else:   # unknown: no PARAM_VALUE but a PARAM_ERROR, as PX4 SITL
            link.send(m.MAVLink_param_error_message(
                msg.get_srcSystem(), msg.get_srcComponent(), name.encode("ascii", "replace"),
                msg.param_index, m.MAV_PARAM_ERROR_DOES_NOT_EXIST))

    def _on_param_request_list(self, link: MavlinkLink, _msg) -> None:
        for i in range(len(self.params)):
            self._send_param(link, i)

    def _on_param_set(self, link: MavlinkLink, msg) -> None:
        name = msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) \
            else str(msg.param_id)
        name = name.rstrip("\x00")
        reason = self.params.set_from_wire(name, msg.param_value, msg.param_type
                                           or MAV_PARAM_TYPE_REAL32)
        if reason:
            self._drop(link, "rejected_param")
            self.statustext(f"param set refused: {reason}"[:50], m.MAV_SEVERITY_WARNING)
        i = self.params.index_of(name)
        if i is not None:
            self._send_param(link, i)  # echo the value in force

    def _on_ftp(self, link: MavlinkLink, msg) -> None:
        payload = bytes(msg.payload)
        seq = payload[0] | payload[1] << 8
        session, opcode = payload[2], payload[3]
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        reply[2] = session
        if opcode in (1, 2):  # TerminateSession, ResetSessions: nothing to do, ACK
            reply[3], reply[4], reply[5] = FTP_ACK, 0, opcode
        else:                 # no file system: NAK so clients fall back at once
            reply[3], reply[4], reply[5] = FTP_NAK, 1, opcode
            reply[12] = FTP_FILE_NOT_FOUND
        link.send(m.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),
                                                           msg.get_srcComponent(), list(reply)))

    def _on_mission(self, link: MavlinkLink, msg) -> None:
        self.missions.handle(link, msg)
        self._flush_events()

    def _on_timesync(self, link: MavlinkLink, msg) -> None:
        if msg.tc1 == 0:
            link.send(m.MAVLink_timesync_message(self.sim.time_us * 1000, msg.ts1))

    def _on_ping(self, link: MavlinkLink, msg) -> None:
        if msg.target_system == 0:
            link.send(m.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                             msg.get_srcComponent()))

    _HANDLERS: dict[int, Callable] = {
        m.MAVLINK_MSG_ID_COMMAND_LONG: _on_command,
        m.MAVLINK_MSG_ID_COMMAND_INT: _on_command,
        m.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: _on_setpoint,
        m.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: _on_setpoint,
        m.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
        m.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
        m.MAVLINK_MSG_ID_PARAM_SET: _on_param_set,
        m.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: _on_ftp,
        **dict.fromkeys(MISSION_MESSAGE_IDS, _on_mission),
        m.MAVLINK_MSG_ID_TIMESYNC: _on_timesync,
        m.MAVLINK_MSG_ID_PING: _on_ping,
    }

    # -- the loop -----------------------------------------------------------------------

    def step(self) -> None:
        """One physics tick plus the telemetry and events it makes due (queued: see
        ``flush``)."""
        sim = self.sim
        sim.step()
        if sim.tick >= self._next_due_tick:
            self._telemetry_due()
        if self._events_sent < len(sim.vehicle.events):
            self._flush_events()
        missions = self.missions   # an upload's timeouts, items reached: rarely anything
        if missions.upload is not None or missions.reached_sent != len(sim.vehicle.reached):
            missions.tick()
        if self.observer is not None:
            self.observer(self)

    def flush(self) -> None:
        """Put every queued message on the wire."""
        for link in self.links:
            link.flush()

    def poll(self) -> None:
        """Read and handle every waiting message (bounded), and send the answers."""
        self._poll()
        self.flush()

    def run(self, should_stop: Callable[[], bool] = lambda: False,
            duration_s: float | None = None,
            on_status: Callable[[VehicleServer], None] | None = None,
            status_every_s: float = 1.0) -> None:
        """Serve until ``should_stop()`` (checked every poll) or ``duration_s`` of sim time."""
        sim = self.sim
        socks = [lk.sock for lk in self.links]
        rate = sim.config.physics_rate_hz
        speed = self.config.speedup
        wall0 = time.monotonic()
        tick0 = sim.tick
        end_tick = None if duration_s is None else tick0 + round(duration_s * rate)
        max_batch = max(1, round(MAX_BATCH_S * rate))
        min_sleep = min_sleep_s(speed)
        next_status = time.monotonic() + status_every_s
        busy = 0.0
        window0 = time.monotonic()
        hold_until: float | None = None  # wall time by which the queued output must leave
        next_lag_report = -math.inf
        self.running = True
        try:
            while not should_stop():
                now = time.monotonic()
                target = tick0 + int((now - wall0) * speed * rate)
                if end_tick is not None:
                    target = min(target, end_tick)
                behind = (target - sim.tick) / rate
                if behind > 1.0:   # cannot keep up: slip the clock rather than burst
                    self.lag_s += behind - 1.0
                    wall0 += (behind - 1.0) / (speed)
                    target = sim.tick + rate
                    if now >= next_lag_report:  # say so, as PX4 SITL's console does
                        next_lag_report = now + LAG_REPORT_WALL_S
                        self.statustext(f"sim behind real time: {self.lag_s:.1f} s lost "
                                        f"at {speed:g}x", m.MAV_SEVERITY_WARNING)
                t_busy = time.monotonic()
                for _ in range(min(max_batch, max(0, target - sim.tick))):
                    self.step()
                self._poll()
                now = time.monotonic()
                if hold_until is None and any(lk.pending for lk in self.links):
                    hold_until = now + OUTPUT_HOLD_WALL_S
                busy += now - t_busy
                if end_tick is not None and sim.tick >= end_tick:
                    break
                if now - window0 >= LOAD_WINDOW_WALL_S:  # SYS_STATUS.load
                    self.load = busy / (now - window0)
                    busy, window0 = 0.0, now
                if on_status and now >= next_status:
                    on_status(self)
                    next_status += status_every_s
                # Sleep until the next tick is due, waking at once on input (sleep_plan).
                due = wall0 + (sim.tick + 1 - tick0) / (speed * rate)
                sleep_s, flush = sleep_plan(time.monotonic(), due, sim.tick >= target,
                                            hold_until, min_sleep)
                if flush:
                    self.flush()
                    hold_until = None
                if sleep_s is not None:
                    select.select(socks, [], [], sleep_s)
        finally:
            self.flush()
            self.running = False

    def close(self) -> None:
        for link in self.links:
            link.close()

    def __enter__(self) -> VehicleServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
