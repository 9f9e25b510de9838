"""The companion's MAVLink link to the vehicle (pymavlink), and what it knows of it.

``VehicleLink`` connects to a URL (``udpin:127.0.0.1:14540`` — PX4's offboard API port —
``udpout:127.0.0.1:14580``, ...), sends heartbeats as an onboard computer
(MAV_TYPE_ONBOARD_CONTROLLER, component MAV_COMP_ID_ONBOARD_COMPUTER) at 1 Hz, reads
everything the vehicle sends, logs every message in and out (``bridge.flight_log``),
tracks the vehicle's state (mode, armed, landed, position, its clock) and sends
commands with retries until acknowledged.

The vehicle is the autopilot on the link: the first system whose component 1 sends an
autopilot's HEARTBEAT (as MAVSDK's ``first_autopilot``), or the system id it is told
(PX4 SITL instance N is system N+1). Its clock is measured only from the stamps PX4
means as "now" (``bridge.stamps``); every message is logged at the vehicle-clock time
it refers to. It reaches the vehicle through a transport
(``bridge.transport``: pymavlink over UDP/TCP/serial on the wall clock, or in lockstep
with the simulator on the vehicle's clock) and reads time only from it.
"""

from __future__ import annotations

import math
import struct
import time
from collections import deque
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as m

from bridge.flight_log import FlightLog
from bridge.link_errors import LinkError
from bridge.px4_events import EventDecoder, fetch_definitions
from bridge.px4_modes import mode_name
from bridge.stamps import clock_stamp_s, sample_stamp_s
from bridge.transport import PymavlinkTransport, Transport
from bridge.vehicle_clock import VehicleClock
from planner.geodetic import global_to_ned

AUTOPILOT_COMPONENT = 1


@dataclass
class VehicleState:
    """What the companion knows of the vehicle (NED, SI units)."""

    heartbeat_wall_s: float | None = None
    heartbeat: object | None = None     # the last HEARTBEAT (pymavlink message)
    custom_mode: int = 0
    armed: bool = False
    system_status: int = 0
    landed_state: int = 0
    prearm_ok: bool = False
    load: float | None = None       # SYS_STATUS.load: share of the vehicle's loop busy
    pos_ned_m: tuple[float, float, float] | None = None
    vel_ned_m_s: tuple[float, float, float] | None = None
    pos_stamp_s: float | None = None
    #: ESTIMATOR_STATUS.pos_horiz_accuracy: the estimator's own 1-sigma horizontal
    #: position error (m), None until a finite positive one arrives
    pos_horiz_accuracy_m: float | None = None
    #: ODOMETRY's yaw variance (pose_covariance[20]) as a standard deviation (rad): the
    #: estimator's own heading uncertainty; None until a finite one arrives
    heading_std_rad: float | None = None
    q_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    home: tuple[float, float, float] | None = None     # lat deg, lon deg, alt m AMSL
    home_local_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # home in local NED
    truth_ned_m: tuple[float, float, float] | None = None  # SIM_STATE, for /vehicle/truth_pose
    #: MISSION_CURRENT: current item, item count, MISSION_STATE, and the ids of the
    #: stored mission and fence (MAVLink 2 extension fields; None if the vehicle's
    #: messages do not carry them)
    mission_seq: int | None = None
    mission_total: int | None = None
    mission_state: int | None = None
    mission_id: int | None = None
    fence_id: int | None = None
    #: COMPONENT_METADATA's URI of the general metadata file (``bridge.px4_events``)
    component_metadata: str | None = None
    #: what the vehicle said: STATUSTEXT, and EVENTs decoded (wall s, severity, text)
    statustexts: deque = field(default_factory=lambda: deque(maxlen=50))

    @property
    def mode_name(self) -> str:
        return mode_name(self.custom_mode)

    def describe(self) -> str:
        """What the vehicle last said of itself (mode, armed, landed state, altitude, its
        last texts), for an error message."""
        landed = {m.MAV_LANDED_STATE_ON_GROUND: "on the ground",
                  m.MAV_LANDED_STATE_IN_AIR: "in the air",
                  m.MAV_LANDED_STATE_LANDING: "landing"}.get(self.landed_state,
                                                             "landed state unknown")
        alt = f", altitude {-self.pos_ned_m[2]:.2f} m" if self.pos_ned_m is not None else ""
        texts = "; ".join(t for _, _, t in list(self.statustexts)[-3:])
        return (f"vehicle: {self.mode_name}, {'armed' if self.armed else 'disarmed'}, "
                f"{landed}{alt}" + (f"; it says: {texts}" if texts else ""))


#: HEARTBEAT types that are not a vehicle's autopilot (ground stations, companions, ...)
_NOT_VEHICLES = frozenset((m.MAV_TYPE_GCS, m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_TYPE_GIMBAL,
                           m.MAV_TYPE_ADSB, m.MAV_TYPE_CAMERA, m.MAV_TYPE_ANTENNA_TRACKER))


def is_autopilot_heartbeat(msg) -> bool:
    """A HEARTBEAT from a vehicle's autopilot (component 1, an autopilot, a vehicle)."""
    return msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == AUTOPILOT_COMPONENT \
        and msg.autopilot != m.MAV_AUTOPILOT_INVALID and msg.type not in _NOT_VEHICLES


class VehicleLink:
    """A pymavlink connection to one vehicle (its autopilot, component 1)."""

    def __init__(self, url: str, log: FlightLog | None = None, signing_key: bytes | None = None,
                 system_id: int = 1, component_id: int = m.MAV_COMP_ID_ONBOARD_COMPUTER,
                 target_system: int | None = None, transport: Transport | None = None) -> None:
        """``url``: a pymavlink URL, opened as a ``PymavlinkTransport`` unless a
        ``transport`` is given (then ``url`` only names it in messages).
        ``target_system``: the vehicle's system id; None takes the first autopilot heard."""
        if transport is None:
            try:
                transport = PymavlinkTransport(url, system_id, component_id)
            except Exception as exc:  # noqa: BLE001 - pymavlink raises many kinds here
                raise LinkError(f"cannot open {url}: {exc}") from None
        if signing_key is not None:
            transport.setup_signing(signing_key)
        self.transport = transport
        #: the link's clock (s) and the log's stamp (ns): the transport's
        self.monotonic = transport.monotonic
        self.time_ns = transport.time_ns
        self.url = url
        self.log = log
        #: the vehicle's system id: the one asked for, else the first autopilot heard
        #: (None until then)
        self.target = target_system
        self.target_asked = target_system
        #: other autopilots heard on the link: system id -> HEARTBEAT (for messages)
        self.other_autopilots: dict[int, object] = {}
        self.clock = VehicleClock(time_source=transport.monotonic)
        if log is not None:
            log.vehicle_ns = self._vehicle_ns_at
        self.state = VehicleState()
        self.received = 0
        self.sent = 0
        self.lost_frames = 0
        self._last_seq: int | None = None
        self._acks: deque = deque(maxlen=50)
        self._last_heartbeat_sent = -math.inf
        self.on_message = None  # optional callback(msg, wall_s)
        #: optional callback(msg) after each LOCAL_POSITION_NED from the vehicle has been
        #: handled (state, log, ``on_message``): the live view's figures
        self.on_estimate = None
        self.params: dict[str, tuple[float, int]] = {}
        self.rtt_s: float | None = None
        self._timesync_sent_ns = 0
        self._last_timesync = -math.inf
        self.interrupt = None   # optional threading.Event: waits end with KeyboardInterrupt
        #: messages read but not yet handled, with their arrival times (link clock, s)
        self._inbox: deque = deque()
        #: the worst, since the caller last reset them: wall seconds a message waited
        #: between its arrival and its handling (the bridge's backlog), and vehicle
        #: seconds the clock estimate stood ahead of a stamp at its arrival
        self.max_backlog_s = 0.0
        self.max_clock_lead_s = 0.0
        self._last_now_s: float | None = None   # the last "now" stamp read (s)
        #: mission-protocol messages addressed to us, for ``bridge.mission_transfer``
        self.mission_inbox: deque = deque(maxlen=1000)
        #: MAVLink FTP replies addressed to us while a transfer waits for them
        #: (``bridge.px4_events``); None otherwise
        self.ftp_inbox: deque | None = None
        #: PX4's EVENTs to text (``bridge.px4_events``: with the vehicle's definitions
        #: once ``load_event_definitions`` has read them)
        self.events = EventDecoder()
        self._event_seq: int | None = None

    # -- time ---------------------------------------------------------------------------

    def publish_ns(self) -> int | None:
        """The vehicle's clock now (ns), what something the bridge logs now is stamped
        with; None before the vehicle's clock is known (the log then stamps the record
        once it is: ``FlightLog.vehicle_ns``)."""
        clock = self.clock
        return int(clock.now() * 1e9) if clock.valid else None

    def _vehicle_ns_at(self, log_ns: int) -> int | None:
        """The vehicle's clock (ns) at the log time ``log_ns`` (the transport's
        ``time_ns``), or None while it is not known."""
        clock = self.clock
        if not clock.valid:
            return None
        then = self.monotonic() - (self.time_ns() - log_ns) * 1e-9
        return max(0, int(clock.now(then) * 1e9))   # not before the vehicle's boot

    def _message_ns(self, msg, from_vehicle: bool, arrival: float,
                    sent_s: float | None = None) -> int | None:
        """What a received message is logged at: its own stamp where PX4 means one
        (``bridge.stamps.sample_stamp_s``), else when it was sent (``sent_s``, the last
        "now" stamp before it), else the vehicle's clock at its arrival."""
        if from_vehicle:
            stamp = sample_stamp_s(msg)
            if stamp is None:
                stamp = sent_s
            if stamp is not None:
                return int(stamp * 1e9)
        clock = self.clock
        return int(clock.now(arrival) * 1e9) if clock.valid else None

    # -- sending ------------------------------------------------------------------------

    def send(self, msg) -> None:
        self.transport.mav.send(msg)
        self.sent += 1
        if self.log is not None:
            self.log.mavlink(msg, "out", self.time_ns(), self.publish_ns())

    def heartbeat_if_due(self, period_s: float = 1.0) -> None:
        """Our heartbeat, and a TIMESYNC request (round-trip time), once a second of the
        link's clock."""
        now = self.monotonic()
        if now - self._last_timesync >= period_s:
            self._last_timesync = now
            self._timesync_sent_ns = max(1, int(now * 1e9))
            self.send(m.MAVLink_timesync_message(0, self._timesync_sent_ns))
        if now - self._last_heartbeat_sent >= period_s:
            self._last_heartbeat_sent = now
            self.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_ONBOARD_CONTROLLER,
                                                  m.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  m.MAV_STATE_ACTIVE, 3))

    # -- receiving ----------------------------------------------------------------------

    def poll(self, timeout_s: float = 0.0, max_messages: int = 10) -> int:
        """Handle up to ``max_messages`` waiting messages, waiting up to ``timeout_s`` for
        the first, and reading for no longer than that (at least one message).

        Bounded both ways so that telemetry never holds up the setpoint stream: at a
        high speed-up the vehicle sends thousands of messages a wall second, each costing
        the bridge its decoding and logging, while a setpoint falls due every few wall
        milliseconds; callers pass the time left until their next setpoint. What is not
        handled waits in the socket, and its arrival time is the kernel's
        (``PymavlinkTransport.read``), so a backlog never makes the vehicle's clock look
        late. In lockstep the wait steps the vehicle instead (``Transport.wait``)."""
        self.heartbeat_if_due()
        deadline = self.monotonic() + timeout_s
        # The wait sees the transport only: frames of a datagram already read wait in
        # the inbox (the vehicle packs a dozen to a datagram), so a poll that stopped
        # early handles them at once rather than waiting for the next datagram.
        if timeout_s > 0 and not self._inbox:
            self.transport.wait(timeout_s)
        n = 0
        inbox = self._inbox
        while n < max_messages:
            if not inbox and not self._read_datagram():
                break
            self._handle(*inbox.popleft())
            n += 1
            if self.monotonic() >= deadline:
                break
        return n

    def _read_datagram(self) -> bool:
        """Read what one datagram holds into the inbox, with its arrival time; False
        when nothing is waiting."""
        got = self.transport.read()
        if got is None:
            return False
        self._arrived(*got)
        return True

    def _arrived(self, msgs: list, arrival: float) -> None:
        """Messages of one datagram: their stamps to the clock at their arrival, then to
        the inbox, each with the last "now" stamp sent before it (this datagram's or an
        earlier one's): a message without a stamp of its own was sent then, in the same
        pass of the vehicle's loop, and is logged at it. The clock lead is measured on
        the datagram's freshest stamp: the vehicle packs what one loop pass made, older
        stamps first."""
        clock, newest = self.clock, None
        entries = []
        for msg in msgs:
            if self.target is None or msg.get_srcSystem() != self.target:
                self._autopilot_heard(msg)
            if self._from_vehicle(msg):
                stamp = clock_stamp_s(msg)
                if stamp is not None:
                    clock.observe(stamp, arrival)
                    self._last_now_s = stamp
                    if newest is None or stamp > newest:
                        newest = stamp
            entries.append((msg, arrival, self._last_now_s))
        if newest is not None:
            lead = clock.now(arrival) - newest
            if lead > self.max_clock_lead_s:
                self.max_clock_lead_s = lead
        self._inbox.extend(entries)

    def _autopilot_heard(self, msg) -> None:
        """A message from a system other than the vehicle: an autopilot's heartbeat makes
        it the vehicle when none was asked for and none is taken yet."""
        if not is_autopilot_heartbeat(msg):
            return
        if self.target is None:
            self.target = msg.get_srcSystem()
        else:
            self.other_autopilots[msg.get_srcSystem()] = msg

    def _from_vehicle(self, msg) -> bool:
        """Sent by the vehicle's autopilot (system ``target``, component 1)."""
        return msg.get_srcSystem() == self.target and \
            msg.get_srcComponent() == AUTOPILOT_COMPONENT

    def _handle(self, msg, arrival: float, sent_s: float | None = None) -> None:
        if msg.get_type() == "BAD_DATA":
            return
        wall = self.monotonic()
        backlog = wall - arrival
        if backlog > self.max_backlog_s:
            self.max_backlog_s = backlog
        self.received += 1
        from_vehicle = self._from_vehicle(msg)
        if from_vehicle:
            self._track_loss(msg.get_seq())
            self._update_state(msg, wall)
        if self.log is not None:
            self.log.mavlink(msg, "in", self.time_ns(),
                             self._message_ns(msg, from_vehicle, arrival, sent_s))
            if from_vehicle:
                self._log_derived(msg, arrival, sent_s)
        if self.on_message is not None:
            self.on_message(msg, wall)
        if self.on_estimate is not None and from_vehicle and \
                msg.get_type() == "LOCAL_POSITION_NED":
            self.on_estimate(msg)

    def _track_loss(self, seq: int) -> None:
        if self._last_seq is not None:
            gap = (seq - self._last_seq - 1) % 256
            if gap < 128:  # larger gaps are reorderings, not losses
                self.lost_frames += gap
        self._last_seq = seq

    def _update_state(self, msg, wall: float) -> None:
        st, kind = self.state, msg.get_type()
        if kind == "HEARTBEAT":
            st.heartbeat_wall_s = wall
            st.heartbeat = msg
            st.custom_mode = msg.custom_mode
            st.armed = bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
            st.system_status = msg.system_status
        elif kind == "LOCAL_POSITION_NED":
            st.pos_ned_m = (msg.x, msg.y, msg.z)
            st.vel_ned_m_s = (msg.vx, msg.vy, msg.vz)
            st.pos_stamp_s = msg.time_boot_ms / 1000.0
        elif kind == "ATTITUDE_QUATERNION":
            st.q_wxyz = (msg.q1, msg.q2, msg.q3, msg.q4)
        elif kind == "EXTENDED_SYS_STATE":
            st.landed_state = msg.landed_state
        elif kind == "ESTIMATOR_STATUS":
            acc = msg.pos_horiz_accuracy
            st.pos_horiz_accuracy_m = acc if math.isfinite(acc) and acc > 0.0 else None
        elif kind == "ODOMETRY":
            var = msg.pose_covariance[20]
            if math.isfinite(var) and var >= 0.0 and math.isfinite(msg.pose_covariance[0]):
                st.heading_std_rad = math.sqrt(var)
        elif kind == "SYS_STATUS":
            st.prearm_ok = bool(msg.onboard_control_sensors_health
                                & m.MAV_SYS_STATUS_PREARM_CHECK)
            st.load = msg.load / 1000.0
        elif kind == "HOME_POSITION":
            st.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            st.home_local_ned_m = (msg.x, msg.y, msg.z)
        elif kind == "SIM_STATE" and st.home is not None:
            lat = msg.lat_int * 1e-7 if msg.lat_int else msg.lat
            lon = msg.lon_int * 1e-7 if msg.lon_int else msg.lon
            st.truth_ned_m = global_to_ned(lat, lon, msg.alt, *st.home)
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
            st.statustexts.append((wall, msg.severity, text))
        elif kind == "COMMAND_ACK":
            self._acks.append((wall, msg))
        elif kind == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else \
                msg.param_id.decode("ascii", "replace")
            self.params[name.rstrip("\x00")] = (msg.param_value, msg.param_type)
        elif kind == "MISSION_CURRENT":
            st.mission_seq, st.mission_total = msg.seq, msg.total
            st.mission_state = getattr(msg, "mission_state", None)
            st.mission_id = getattr(msg, "mission_id", None)
            st.fence_id = getattr(msg, "fence_id", None)
        elif kind in _MISSION_TRANSFER:
            self.mission_inbox.append(msg)
        elif kind == "EVENT":
            self._event(msg, wall)
        elif kind == "COMPONENT_METADATA":
            uri = msg.uri if isinstance(msg.uri, str) else msg.uri.decode("ascii", "replace")
            st.component_metadata = uri.rstrip("\x00")
        elif kind == "FILE_TRANSFER_PROTOCOL" and self.ftp_inbox is not None:
            self.ftp_inbox.append(msg)
        elif kind == "TIMESYNC" and msg.tc1 != 0 and msg.ts1 == self._timesync_sent_ns:
            self.rtt_s = self.monotonic() - msg.ts1 / 1e9

    def _event(self, msg, wall: float) -> None:
        """A PX4 EVENT for everyone or for us: its text beside the STATUSTEXTs, and in
        the log's ``/vehicle/events``."""
        if msg.destination_system not in (0, self.transport.mav.srcSystem) or \
                msg.sequence == self._event_seq:
            return   # another's, or sent again
        self._event_seq = msg.sequence
        level, text = self.events.decode(msg)
        if level >= 8:
            return   # "protocol" and "disabled": the events protocol's own, not for people
        self.state.statustexts.append((wall, level, text))
        if self.log is not None:
            self.log.vehicle_event(level, text, self.time_ns(), int(msg.event_time_boot_ms * 1e6))

    def load_event_definitions(self) -> str:
        """Read the vehicle's event definitions (``bridge.px4_events``), so that its EVENTs
        are read as text from now on; a line saying what came of it."""
        definitions, how = fetch_definitions(self)
        if definitions is not None:
            try:
                self.events = EventDecoder(definitions)
            except Exception as exc:  # noqa: BLE001 - libevents raises on bad definitions
                return f"the vehicle's event definitions could not be used: {exc!r}"
        return how

    def _log_derived(self, msg, arrival: float, sent_s: float | None) -> None:
        kind = msg.get_type()
        st = self.state
        if kind == "LOCAL_POSITION_NED":
            self.log.pose("/vehicle/pose", msg.x, msg.y, msg.z, st.q_wxyz, self.time_ns(),
                          int(msg.time_boot_ms * 1e6))
        elif kind == "GLOBAL_POSITION_INT":
            self.log.location("/vehicle/location", msg.lat * 1e-7, msg.lon * 1e-7,
                              msg.alt * 1e-3, self.time_ns(),
                              self._message_ns(msg, True, arrival, sent_s))
        elif kind == "SIM_STATE" and st.truth_ned_m is not None:
            self.log.pose("/vehicle/truth_pose", *st.truth_ned_m,
                          (msg.q1, msg.q2, msg.q3, msg.q4), self.time_ns(),
                          self._message_ns(msg, True, arrival, sent_s))

    # -- conveniences -------------------------------------------------------------------

    def catch_up(self, max_wall_s: float = 5.0) -> int:
        """Handle everything that queued up while the companion was busy (planning), then
        forget the backlog it made: the start-up check and the live checks measure the
        flight, not the planning before it. The number of messages handled."""
        total, deadline = 0, time.monotonic() + max_wall_s
        while time.monotonic() < deadline:
            n = self.poll(0.0, max_messages=200)
            total += n
            if n == 0:
                break
        self.max_backlog_s = self.max_clock_lead_s = 0.0
        return total

    def heartbeat_age_s(self) -> float:
        hb = self.state.heartbeat_wall_s
        return math.inf if hb is None else self.monotonic() - hb

    def wait_for(self, predicate, timeout_s: float, what: str) -> None:
        """Poll until ``predicate()``; LinkError naming ``what`` after ``timeout_s`` (the
        link's clock: wall seconds, or vehicle seconds in lockstep)."""
        deadline = self.monotonic() + timeout_s
        while not predicate():
            if self.interrupt is not None and self.interrupt.is_set():
                raise KeyboardInterrupt
            remaining = deadline - self.monotonic()
            if remaining <= 0:
                raise LinkError(f"timed out after {timeout_s:g} s waiting for {what}")
            self.poll(min(remaining, 0.05))

    def wait_heartbeat(self, timeout_s: float) -> None:
        """Until the vehicle's autopilot (the one asked for, or any) sends a heartbeat;
        LinkError naming the URL and what was heard instead after ``timeout_s``."""
        try:
            self.wait_for(lambda: self.state.heartbeat_wall_s is not None, timeout_s,
                          f"a heartbeat from the vehicle on {self.url}")
        except LinkError:
            who = ("an autopilot" if self.target_asked is None else
                   f"system {self.target_asked}, component 1")
            heard = ""
            if self.other_autopilots:
                ids = ", ".join(str(s) for s in sorted(self.other_autopilots))
                heard = (f"; heard the autopilot of system {ids} instead (fly it with "
                         f"--system-id {min(self.other_autopilots)}, or without --system-id)")
            raise LinkError(f"no vehicle on {self.url}: no heartbeat from {who} within "
                            f"{timeout_s:g} s{heard}") from None

    def describe_vehicle(self) -> str:
        """The vehicle taken, for a person: system id, autopilot, type, and how."""
        hb = self.state.heartbeat
        how = "the system asked for" if self.target_asked is not None else \
            "the first autopilot on the link"
        if hb is None:
            return f"system {self.target} ({how})"
        autopilot = {m.MAV_AUTOPILOT_PX4: "PX4", m.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot",
                     m.MAV_AUTOPILOT_GENERIC: "generic"}.get(hb.autopilot,
                                                               f"autopilot {hb.autopilot}")
        kind = {m.MAV_TYPE_QUADROTOR: "quadrotor", m.MAV_TYPE_HEXAROTOR: "hexarotor",
                m.MAV_TYPE_OCTOROTOR: "octorotor"}.get(hb.type, f"MAV_TYPE {hb.type}")
        return f"system {self.target}, {autopilot} {kind} ({how})"

    def read_param(self, name: str, timeout_s: float = 1.0) -> float | None:
        """A parameter's value (REAL32 as is, INT32 decoded bytewise), or None."""
        return self.read_params([name], timeout_s)[name]

    def read_params(self, names: list[str], timeout_s: float = 1.0) -> dict[str, float | None]:
        """Several parameters at once, each asked for up to three times within
        ``timeout_s`` (the link's clock); None for a name the vehicle does not answer (PX4 answers
        nothing for an unknown name)."""
        for name in names:
            self.params.pop(name, None)
        for _ in range(3):
            missing = [n for n in names if n not in self.params]
            if not missing:
                break
            for name in missing:
                self.send(m.MAVLink_param_request_read_message(
                    self.target, AUTOPILOT_COMPONENT, name.encode("ascii"), -1))
            try:
                self.wait_for(lambda: all(n in self.params for n in names), timeout_s / 3,
                              f"parameters {', '.join(missing)}")
            except LinkError:
                continue
        out: dict[str, float | None] = {}
        for name in names:
            if name not in self.params:
                out[name] = None
                continue
            value, kind = self.params[name]
            if kind == m.MAV_PARAM_TYPE_INT32:
                value = struct.unpack("<i", struct.pack("<f", value))[0]
            out[name] = float(value)
        return out

    def command(self, command: int, *params: float, timeout_s: float = 0.5,
                attempts: int = 8, while_waiting=None, done=None) -> tuple[int, str]:
        """COMMAND_LONG, resent until acknowledged: (MAV_RESULT, the vehicle's reason).

        ``while_waiting()`` is called between reads (the flight keeps its setpoint
        stream alive through a slow or lossy ACK). Eight sends, 0.5 s apart: on a link
        losing 20 % each way a send-and-ACK fails with 1 − 0.8² = 36 %, eight in a row
        with 0.36⁸ ≈ 1/3500. ``done()``: the command's effect as the vehicle's HEARTBEAT
        shows it (armed, the mode): a heartbeat after the first send that shows it counts
        as the ACK (ACCEPTED), for an ACK lost on the way, so that a vehicle already
        armed (or switched) is not left waiting on an ACK that never comes. Raises
        LinkError when neither comes.
        """
        p = list(params) + [math.nan] * (7 - len(params))
        first_sent = self.monotonic()
        for attempt in range(attempts):
            sent_at = self.monotonic()
            self.send(m.MAVLink_command_long_message(self.target, AUTOPILOT_COMPONENT,
                                                     command, attempt, *p))
            deadline = sent_at + timeout_s
            while self.monotonic() < deadline:
                self.poll(max(0.0, min(0.005 if while_waiting else 0.02,
                                       deadline - self.monotonic())))
                if while_waiting is not None:
                    while_waiting()
                for wall, ack in list(self._acks):
                    if ack.command == command and wall >= sent_at:
                        self._acks.clear()
                        if ack.result == m.MAV_RESULT_IN_PROGRESS:
                            deadline = self.monotonic() + timeout_s
                            continue
                        refused = ack.result != m.MAV_RESULT_ACCEPTED
                        return ack.result, self._reason_since(sent_at,
                                                              0.3 if refused else 0.0)
                hb = self.state.heartbeat_wall_s
                if done is not None and hb is not None and hb > first_sent and done():
                    return m.MAV_RESULT_ACCEPTED, "its ACK lost: seen in its heartbeat"
        raise LinkError(f"command {command} not acknowledged after {attempts} tries")

    def _reason_since(self, since_wall: float, wait_s: float = 0.0) -> str:
        """What the vehicle said (STATUSTEXT or EVENT, warning or worse) since
        ``since_wall``, waiting up to ``wait_s`` for it: the reason of a refusal comes
        with its ACK or just after."""
        deadline = self.monotonic() + wait_s
        self.poll(0.0)
        while True:
            texts = [t for wall, sev, t in self.state.statustexts if wall >= since_wall - 0.05
                     and sev <= m.MAV_SEVERITY_WARNING]
            left = deadline - self.monotonic()
            if texts or left <= 0:
                return "; ".join(dict.fromkeys(texts))
            self.poll(min(left, 0.02))

    def close(self) -> None:
        self.transport.close()


_MISSION_TRANSFER = frozenset(("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
                               "MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST"))
