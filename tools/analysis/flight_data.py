"""The time series of one flight, taken out of its log (``log_reader``) as numpy arrays.

Frames and clocks: positions and velocities are local NED (north, east, down; m, m/s)
around the vehicle's home, angles radians. Every time here is the *vehicle's* clock in
seconds since its boot: the log's ``publish_time``, which the bridge takes from the
messages' own ``time_boot_ms`` / ``time_usec`` (``bridge.stamps``), never the wall
clock (kept only as when a setpoint was sent, ``wall_s``). ``plan_t`` maps vehicle time
to time along the plan (s since the plan's t = 0, ``/plan/execution``).

Where each series comes from:

- truth: ``SIM_STATE`` (the simulator's), lat/lon in 1e-7 deg around ``HOME_POSITION``
  with the bridge's map projection (``planner.geodetic``, PX4's); SIM_STATE has no stamp of its
  own, its publish time is the last vehicle stamp the bridge had seen (the same tick's);
- estimate: ``LOCAL_POSITION_NED`` (position, velocity) and ``ATTITUDE`` (roll, pitch,
  yaw); its 1-sigma from ``ODOMETRY``'s covariance diagonals;
- reference: ``/plan/trajectory`` (``planner.Trajectory``) shifted by the execution
  record's N/E offset;
- setpoints: ``/mavlink/out/SET_POSITION_TARGET_LOCAL_NED`` (vehicle time_boot_ms, and the
  wall time they were sent);
- position targets (the reference of setpoint tracking, ``setpoint_tracking``): the
  setpoints sent, else the vehicle's own ``POSITION_TARGET_LOCAL_NED`` reports; an axis
  the type mask ignores is NaN; attitude targets: ``ATTITUDE_TARGET``'s quaternion;
- modes: HEARTBEAT's custom_mode and armed flag from the vehicle (``flight_modes``).

A tlog (``tlog_reader``) arrives in the same channels; a PX4 ULog fills the same fields
from its own topics (``ulog_flight``). ``sources`` names what each series came from.

Anything missing is None, with the reason in ``missing``; nothing here raises on a log
that lacks a channel. The channels whose payloads are read are :data:`CHANNELS` (a
reader may keep only those); each is decoded straight into the columns it gives.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from bridge.px4_modes import LAND, MISSION, RTL, TAKEOFF, mode_name
from planner.geodetic import global_to_ned
from planner.trajectory import Trajectory, TrajectoryFileError
from tools.analysis.flight_modes import POSITION_MODES, ModeChange
from tools.analysis.log_reader import RecoveredLog
from tools.analysis.topic import integer, number, source_of

_NS = 1e-9


@dataclass
class Series:
    """Samples at vehicle times ``t_s`` [N]; ``values`` name -> array [N] or [N, k]."""

    t_s: np.ndarray
    values: dict[str, np.ndarray]

    @classmethod
    def clean(cls, t_s: np.ndarray, values: dict[str, np.ndarray]) -> Series:
        """Samples with a finite time, in time order (a log is in receipt order)."""
        t_s = np.asarray(t_s, float)
        keep = np.flatnonzero(np.isfinite(t_s))
        order = keep[np.argsort(t_s[keep], kind="stable")]
        return cls(t_s[order], {k: np.asarray(v)[order] for k, v in values.items()})

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[name]

    def __len__(self) -> int:
        return len(self.t_s)

    def window(self, t_from: float, t_to: float) -> Series:
        keep = (self.t_s >= t_from) & (self.t_s <= t_to)
        return Series(self.t_s[keep], {k: v[keep] for k, v in self.values.items()})


#: setpoints farther apart than this (s) around a sample leave it out: the stream stopped
#: (PX4's logger writes trajectory_setpoint at 5 Hz by default: 0.2 s apart)
MAX_SETPOINT_GAP_S = 1.0


def interpolate(targets: Series, key: str, t: np.ndarray,
                max_gap_s: float = MAX_SETPOINT_GAP_S) -> np.ndarray:
    """``targets[key]`` linearly interpolated at ``t`` [N] -> [N, k]; NaN outside the
    stream, across a gap longer than ``max_gap_s``, and where a neighbour is NaN."""
    tt = targets.t_s
    v = np.asarray(targets[key], float)
    flat = v.ndim == 1
    v = v.reshape(len(tt), -1)
    out = np.full((len(t), v.shape[1]), math.nan)
    if len(tt) == 0:
        return out[:, 0] if flat else out
    hi = np.searchsorted(tt, t, side="left")
    exact = (hi < len(tt)) & (tt[np.minimum(hi, len(tt) - 1)] == t)
    lo = hi - 1
    ok = (lo >= 0) & (hi < len(tt))
    lo_c, hi_c = np.clip(lo, 0, len(tt) - 1), np.clip(hi, 0, len(tt) - 1)
    gap = tt[hi_c] - tt[lo_c]
    ok &= gap <= max_gap_s
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(gap > 0, (t - tt[lo_c]) / np.where(gap > 0, gap, 1.0), 0.0)
    out[ok] = v[lo_c[ok]] + w[ok, None] * (v[hi_c[ok]] - v[lo_c[ok]])
    out[exact] = v[hi_c[exact]]
    return out[:, 0] if flat else out


@dataclass
class Execution:
    """Where the plan was flown: its t = 0 on the vehicle clock, the N/E offset."""

    t0_vehicle_s: float
    offset_ne_m: tuple[float, float]
    rate_hz: float | None
    source: str  # "/plan/execution" or the event it was inferred from


@dataclass
class FlightData:
    """Everything the analysis works from; see the module docstring."""

    log: RecoveredLog
    trajectory: Trajectory | None = None
    execution: Execution | None = None
    home: tuple[float, float, float] | None = None
    truth: Series | None = None
    estimate: Series | None = None
    attitude: Series | None = None
    sigma: Series | None = None
    setpoints: Series | None = None
    #: ``/mission/vehicle``: the ground-station mission a plan was made from (items,
    #: fence, waypoints in local NED; ``bridge.vehicle_mission``), or None
    vehicle_mission: dict | None = None
    #: (vehicle time s, seq) of every MISSION_ITEM_REACHED the vehicle sent
    items_reached: list[tuple[float, int]] = field(default_factory=list)
    #: seq -> MAV_CMD of the mission items the log saw go either way (an upload's or a
    #: download's MISSION_ITEM_INT)
    item_commands: dict[int, int] = field(default_factory=dict)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    #: the mode timeline (vehicle clock), and the reference of setpoint tracking
    modes: list[ModeChange] = field(default_factory=list)
    #: (vehicle time s, landed) at each change of the vehicle's landed state
    landed: list[tuple[float, bool]] = field(default_factory=list)
    #: position targets: "pos" [N, 3] local NED (m, NaN where not set), "yaw" [N] (rad)
    position_targets: Series | None = None
    #: attitude targets: "att" [N, 3] roll, pitch, yaw (rad)
    attitude_targets: Series | None = None
    #: ``/plan/replans`` and ``/plan/versions`` of a flight replanned in flight
    #: (``bridge.replanning``): one record per replan, one per plan spliced in
    replans: list[dict] = field(default_factory=list)
    versions: list[dict] = field(default_factory=list)
    #: ``/vehicle/response`` (``bridge.vehicle_response``): the drag the bridge
    #: identified in flight and the feed-forward it flew; the last one (None: none)
    response: dict | None = None
    #: the vehicle and its software as the log names them
    info: dict[str, str] = field(default_factory=dict)
    #: series name -> the topics / messages it was read from
    sources: dict[str, str] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)

    @property
    def limits(self) -> dict[str, float]:
        if self.trajectory is None:
            return {}
        lim = self.trajectory.metadata.get("limits", {})
        return {k: float(v) for k, v in lim.items() if isinstance(v, (int, float))}

    @property
    def plan_is_2d(self) -> bool:
        """A 2D plan (fixed altitude, θ = 0): it has no pitch to fly or check."""
        return self.trajectory is not None and self.trajectory.metadata.get("dim", 3) == 2

    def plan_t(self, t_vehicle: np.ndarray) -> np.ndarray:
        return t_vehicle - self.execution.t0_vehicle_s

    def reference(self, t_vehicle: np.ndarray):
        """The reference (``TrajectorySample``) at vehicle times, in vehicle NED."""
        s = self.trajectory.sample(np.clip(self.plan_t(np.asarray(t_vehicle, float)), 0.0,
                                           self.trajectory.duration_s))
        off = np.array([self.execution.offset_ne_m[0], self.execution.offset_ne_m[1], 0.0])
        return s, s.pos_ned_m + off

    @property
    def replanned_end_s(self) -> float | None:
        """Vehicle time the reference of a replanned flight ends: where the newest plan
        spliced in ends (earlier versions were cut at their successor's splice), or
        None."""
        ends = [(_i(v.get("version"), -1), _f(v.get("t0_vehicle_s")) + _f(v.get("duration_s")))
                for v in self.versions]
        ends = [(k, e) for k, e in ends if math.isfinite(e)]
        return max(ends)[1] if ends else None

    @property
    def plan_window(self) -> tuple[float, float] | None:
        """[start, end] of the plan on the vehicle clock (to the end of the newest plan
        spliced in, for a flight replanned in flight: sooner or later than the first
        plan's, and what follows it is the hold, or the landing)."""
        if self.trajectory is None or self.execution is None:
            return None
        t0 = self.execution.t0_vehicle_s
        replanned = self.replanned_end_s
        return t0, replanned if replanned is not None else t0 + self.trajectory.duration_s


#: a payload value as a float (NaN unless a number), as an int (else a default)
_f, _i = number, integer
#: the (system, component) a logged MAVLink message came from; (0, 0) if unknown
source = source_of

#: the channels whose payloads the analysis reads (the others: their times, and the
#: sources of the vehicle's MAVLink messages, ``topic.Sources``)
CHANNELS = frozenset({
    "/plan/trajectory", "/plan/execution", "/plan/replans", "/plan/versions",
    "/mission/vehicle", "/vehicle/response", "/vehicle/events", "/bridge/events",
    "/bridge/stream_rates",
    "/mavlink/out/SET_POSITION_TARGET_LOCAL_NED", "/mavlink/out/COMMAND_LONG",
    "/mavlink/out/MISSION_ITEM_INT", "/mavlink/in/MISSION_ITEM_INT",
    "/mavlink/in/MISSION_ITEM_REACHED", "/mavlink/in/HEARTBEAT", "/mavlink/in/STATUSTEXT",
    "/mavlink/in/EXTENDED_SYS_STATE", "/mavlink/in/COMMAND_ACK",
    "/mavlink/in/HOME_POSITION", "/mavlink/in/SIM_STATE", "/mavlink/in/LOCAL_POSITION_NED",
    "/mavlink/in/ATTITUDE", "/mavlink/in/ODOMETRY", "/mavlink/in/POSITION_TARGET_LOCAL_NED",
    "/mavlink/in/ATTITUDE_TARGET", "/mavlink/in/AUTOPILOT_VERSION"})


#: the fields read of the channels read as columns (``Topic.columns``, ``Topic.values``):
#: a reader that decodes each message itself (``tlog_reader``) keeps these as typed
#: columns instead of the channel's payloads
_TRUTH = ("lat_int", "lon_int", "lat", "lon", "alt", "vn", "ve", "vd", "roll", "pitch",
          "yaw", "xacc", "yacc", "zacc")
_LOCAL_POSITION = ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz")
_ATTITUDE = ("time_boot_ms", "roll", "pitch", "yaw")
_DIAG = (0, 6, 11, 15, 18, 20)  # the diagonal of a row-major upper triangle of 6x6
_ODOMETRY = ("time_usec", ("pose_covariance", 21, _DIAG),
             ("velocity_covariance", 21, _DIAG[:3]))
_SETPOINT = ("time_boot_ms", "x", "y", "z")
_TARGET = (*_SETPOINT, "yaw")
_ATTITUDE_TARGET = ("time_boot_ms", ("q", 4))
FIELDS = {
    "/mavlink/in/SIM_STATE": _TRUTH,
    "/mavlink/in/LOCAL_POSITION_NED": _LOCAL_POSITION,
    "/mavlink/in/ATTITUDE": _ATTITUDE,
    "/mavlink/in/ODOMETRY": _ODOMETRY,
    "/mavlink/out/SET_POSITION_TARGET_LOCAL_NED": (*_TARGET, "type_mask", "target_system"),
    "/mavlink/in/POSITION_TARGET_LOCAL_NED": (*_TARGET, "type_mask"),
    "/mavlink/in/ATTITUDE_TARGET": (*_ATTITUDE_TARGET, "type_mask"),
}


def _rows(a: np.ndarray, block: int = 4096):
    """The rows of ``a`` [N, k] as lists of floats, converted ``block`` rows at a time
    (not the whole array's Python floats at once)."""
    for at in range(0, len(a), block):
        yield from a[at:at + block].tolist()


def _columns(topic, *fields) -> np.ndarray:
    """``topic.columns``: [N, k] float, NaN where a value is not a number."""
    return topic.columns(*fields)


def load_flight(log: RecoveredLog, release: bool = False) -> FlightData:
    """Assemble the series of ``log``; what cannot be built is named in ``missing``.
    ``release``: let go of each channel of :data:`FIELDS` (the big ones) once its series
    is built (``RecoveredLog.release_payloads``), so that they are not all held at once
    with the series; its times and sources stay."""
    fd = FlightData(log)
    done = log.release_payloads if release else (lambda names: None)
    if log.format == "mcap":
        _vehicle(fd)
    _trajectory(fd)
    _execution(fd)
    _events(fd)
    _home(fd)
    _truth(fd)
    done(["/mavlink/in/SIM_STATE"])
    _estimate(fd)
    done(["/mavlink/in/LOCAL_POSITION_NED", "/mavlink/in/ATTITUDE", "/mavlink/in/ODOMETRY"])
    _setpoints(fd)
    _targets(fd)
    done(FIELDS)
    _info(fd)
    _mission(fd)
    fd.replans = [d for d in fd.log.decoded("/plan/replans") if isinstance(d, dict)]
    fd.versions = [d for d in fd.log.decoded("/plan/versions") if isinstance(d, dict)]
    responses = [d for d in fd.log.decoded("/vehicle/response") if isinstance(d, dict)]
    fd.response = responses[-1] if responses else None
    return fd


#: EXTENDED_SYS_STATE.landed_state: on the ground
_MAV_LANDED_STATE_ON_GROUND = 1
#: HEARTBEAT.autopilot of a component that is not an autopilot (a GCS, a companion)
_MAV_AUTOPILOT_INVALID = 8


def _vehicle(fd: FlightData) -> None:
    """The vehicle's (system, component): the system the bridge addressed its setpoints
    and commands to (the one it flew), its autopilot component; without any, the first
    autopilot HEARTBEAT's source. Then ``_only_the_vehicle``."""
    addressed: Counter = Counter()
    for name in ("/mavlink/out/SET_POSITION_TARGET_LOCAL_NED", "/mavlink/out/COMMAND_LONG"):
        topic = fd.log.topics.get(name)
        for value in (topic.values("target_system") if topic is not None else ()):
            system = _i(value)
            if system:
                addressed[system] += 1
    flown = addressed.most_common(1)[0][0] if addressed else None
    hb = fd.log.topics.get("/mavlink/in/HEARTBEAT")
    for d in (hb.rows() if hb is not None else ()):
        src = source(d)
        if _i(d.get("autopilot")) not in (None, _MAV_AUTOPILOT_INVALID) and src != (0, 0) \
                and (flown is None or src[0] == flown):
            fd.log.vehicle = src
            break
    else:
        if flown is not None:
            fd.log.vehicle = (flown, 1)
    _only_the_vehicle(fd)


def _only_the_vehicle(fd: FlightData) -> None:
    """Leave out of ``/mavlink/in/*`` what other systems sent: the log keeps every
    message the bridge heard (another vehicle's on the same port, a ground station's),
    but the flight's figures are the vehicle's own. Said in the reader's notes."""
    system = fd.log.vehicle[0]
    others: Counter = Counter()
    for name, topic in fd.log.topics.items():
        if not name.startswith("/mavlink/in/") or topic.sources is None:
            continue
        sources = topic.sources
        keep = sources.named_in((system, 0))   # 0: not known; no source named: kept
        if keep.all():
            continue
        for k in np.flatnonzero(~keep):
            others[sources.odd_named.get(int(k), int(sources.named[k]))] += 1
        topic.select(keep)
    if others:
        fd.log.notes.append(
            "left out what other systems sent (the flight is system "
            f"{system}'s): " + ", ".join(f"system {s}: {n} messages"
                                        for s, n in sorted(others.items())))


def _mission(fd: FlightData) -> None:
    docs = fd.log.decoded("/mission/vehicle")
    if docs and isinstance(docs[-1], dict):
        fd.vehicle_mission = docs[-1]
    for topic in ("/mavlink/out/MISSION_ITEM_INT", "/mavlink/in/MISSION_ITEM_INT"):
        for d in fd.log.decoded(topic):
            seq, cmd = _i(d.get("seq")), _i(d.get("command"))
            if seq is not None and cmd is not None and not _i(d.get("mission_type"), 0):
                fd.item_commands[seq] = cmd
    reached = fd.log.topic("/mavlink/in/MISSION_ITEM_REACHED")
    if reached is not None:
        for pub, d in zip(reached.publish_ns.tolist(), reached.rows(), strict=True):
            seq = _i(d.get("seq"))
            if seq is not None:
                fd.items_reached.append((pub * _NS, seq))


def _trajectory(fd: FlightData) -> None:
    docs = fd.log.decoded("/plan/trajectory")
    if not docs:
        fd.missing["reference"] = ("no /plan/trajectory channel in the log" if
                                   fd.log.format == "mcap" else "a MAVLink telemetry log "
                                   "has no minimum-time plan: tracking is against the "
                                   "setpoints")
        return
    try:
        fd.trajectory = Trajectory.from_dict(docs[-1], "/plan/trajectory")
    except TrajectoryFileError as exc:
        fd.missing["reference"] = f"the stored plan is unreadable: {exc}"


def _execution(fd: FlightData) -> None:
    topic = fd.log.topic("/plan/execution")
    if topic is not None:
        d = topic.decoded()[-1]
        off = d.get("offset_ne_m")
        off = (_f(off[0]), _f(off[1])) if isinstance(off, list) and len(off) == 2 else (0., 0.)
        t0 = _f(d.get("t0_vehicle_s"))
        if math.isfinite(t0) and all(math.isfinite(x) for x in off):
            rate = _f(d.get("rate_hz"))
            fd.execution = Execution(t0, off, rate if math.isfinite(rate) else None,
                                     "/plan/execution")
            return
    # Older logs: the "flying the plan" event, stamped with the vehicle clock.
    ev = fd.log.topic("/bridge/events")
    if ev is not None:
        for pub, d in zip(ev.publish_ns.tolist(), ev.rows(), strict=True):
            if str(d.get("message", "")).startswith("flying the plan"):
                fd.execution = Execution(pub * _NS, (0.0, 0.0), None, "the 'flying the plan' "
                                         "event (no /plan/execution record)")
                return
    if topic is not None:
        fd.missing["plan_start"] = "the /plan/execution record is malformed"
    elif fd.trajectory is not None:
        fd.missing["plan_start"] = ("the log ends before the plan was started (no "
                                    "/plan/execution record)")


def _events(fd: FlightData) -> None:
    levels = {1: "debug", 2: "info", 3: "warning", 4: "error", 5: "fatal"}
    ev = fd.log.topic("/bridge/events")
    if ev is not None:
        for pub, d in zip(ev.publish_ns.tolist(), ev.rows(), strict=True):
            fd.events.append((pub * _NS, levels.get(_i(d.get("level")), "info"),
                              "bridge: " + str(d.get("message", ""))))
    st = fd.log.topic("/mavlink/in/STATUSTEXT")
    said = set()
    if st is not None:
        for pub, d in zip(st.publish_ns.tolist(), st.rows(), strict=True):
            sev = _i(d.get("severity"), 6)
            text = str(d.get("text", ""))
            said.add((round(pub * _NS, 1), text))
            fd.events.append((pub * _NS, "warning" if sev <= 4 else "info",
                              "vehicle: " + text))
    vehicle_said = _vehicle_events(fd)
    for t, level, text in vehicle_said:
        if (round(t, 1), text) not in said:   # PX4 may send one report both ways
            fd.events.append((t, levels.get(level, "info"), "vehicle: " + text))
    hb = fd.log.topic("/mavlink/in/HEARTBEAT")
    if hb is not None:
        commanded = _commanded(fd)
        last, last_seen, timed = None, -math.inf, 0
        for pub, d in zip(hb.publish_ns.tolist(), hb.rows(), strict=True):
            if source(d) != fd.log.vehicle:
                continue  # another component's heartbeat (a GCS, the bridge's own echo)
            state = (_i(d.get("custom_mode")), bool(_i(d.get("base_mode"), 0) & 128))
            t = pub * _NS
            if state != last:
                at = _commanded_at(commanded, last, state, last_seen, t)
                if last is not None and state[1] != last[1]:
                    # armed or disarmed: PX4's own event says when, on its clock
                    said_at = _said(vehicle_said, ARMING_EVENTS[state[1]], last_seen, t)
                    at = at if said_at is None else said_at
                timed += at is not None
                t_change = t if at is None else at
                mode = mode_name(state[0])
                fd.events.append((t_change, "mode", f"vehicle: {mode}, "
                                  f"{'armed' if state[1] else 'disarmed'}"))
                fd.modes.append(ModeChange(t_change, mode, state[1],
                                           mode in POSITION_MODES))
                last = state
            last_seen = t
        if fd.modes:
            fd.sources["modes"] = (
                "HEARTBEAT (custom_mode, base_mode's armed flag): a change from the first "
                "heartbeat that shows it (1 Hz: up to a second late), or, when a command "
                "accepted since the previous heartbeat leads there, from its COMMAND_ACK"
                ", and an arming change from PX4's own event saying so (/vehicle/events)"
                f" ({timed} of {len(fd.modes)} changes timed so)")
    ess = fd.log.topic("/mavlink/in/EXTENDED_SYS_STATE")
    if ess is not None:
        last_seen, timed = -math.inf, 0
        for pub, d in zip(ess.publish_ns.tolist(), ess.rows(), strict=True):
            state = _i(d.get("landed_state"))
            if source(d) != fd.log.vehicle or not state:
                continue  # MAV_LANDED_STATE_UNDEFINED
            landed = state == _MAV_LANDED_STATE_ON_GROUND
            t = pub * _NS
            if not fd.landed or fd.landed[-1][1] != landed:
                at = _said(vehicle_said, LANDED_EVENTS[landed], last_seen, t) \
                    if fd.landed else None
                timed += at is not None
                fd.landed.append((t if at is None else at, landed))
            last_seen = t
        if fd.landed:
            fd.sources["landed"] = (
                "EXTENDED_SYS_STATE (landed_state; 5 Hz: up to 0.2 s late), a change from "
                "PX4's own event saying so where the log has it (/vehicle/events: "
                f"{timed} of {len(fd.landed)} changes)")
    ack = fd.log.topic("/mavlink/in/COMMAND_ACK")
    if ack is not None:
        # here: a ULog has no such topic, and its analysis then never loads pymavlink
        from bridge.command_results import RESULT_NAMES

        for pub, d in zip(ack.publish_ns.tolist(), ack.rows(), strict=True):
            result = _i(d.get("result"))
            fd.events.append((pub * _NS, "command", f"vehicle: command {d.get('command')} "
                              f"{RESULT_NAMES.get(result, result)}"))
    fd.events.sort(key=lambda e: e[0])


#: PX4's events (commander) that say the vehicle was armed / disarmed, and that it took
#: off / landed, as their text begins (PX4's event definitions, in English)
ARMING_EVENTS = {True: ("Armed by",), False: ("Disarmed by",)}
LANDED_EVENTS = {False: ("Takeoff detected",), True: ("Landing detected",)}


def _vehicle_events(fd: FlightData) -> list[tuple[float, int, str]]:
    """(PX4 time s, foxglove level, text) of the vehicle's own events the bridge decoded
    (``/vehicle/events``: PX4's EVENTs, stamped with their event_time_boot_ms)."""
    ev = fd.log.topic("/vehicle/events")
    if ev is None:
        return []
    return [(pub * _NS, _i(d.get("level"), 2), str(d.get("message", "")))
            for pub, d in zip(ev.publish_ns.tolist(), ev.rows(), strict=True)]


def _said(events, prefixes: tuple[str, ...], t_from: float, t_to: float) -> float | None:
    """When the vehicle first said one of ``prefixes`` in (t_from, t_to], or None."""
    for t, _level, text in events:
        if t_from < t <= t_to and text.startswith(prefixes):
            return t
    return None


#: MAV_CMD_NAV_RETURN_TO_LAUNCH, _NAV_LAND, _NAV_TAKEOFF, _MISSION_START: the PX4 mode
#: each switches to when accepted (PX4's commander)
_MODE_COMMANDS = {20: RTL, 21: LAND, 22: TAKEOFF, 300: MISSION}
_CMD_DO_SET_MODE, _CMD_ARM_DISARM = 176, 400


def _effect(cmd: int, d: dict):
    """What an accepted COMMAND_LONG does to (custom_mode, armed), or None."""
    if cmd == _CMD_ARM_DISARM and math.isfinite(_f(d.get("param1"))):
        armed = _f(d.get("param1")) >= 0.5
        return lambda s: (s[0], armed)
    if cmd == _CMD_DO_SET_MODE and math.isfinite(_f(d.get("param2"))):
        sub = _f(d.get("param3"))
        mode = int(_f(d.get("param2"))) << 16 | (int(sub) if math.isfinite(sub) else 0) << 24
        return lambda s: (mode, s[1])
    if cmd in _MODE_COMMANDS:
        return lambda s: (_MODE_COMMANDS[cmd], s[1])
    return None


def _commanded(fd: FlightData) -> list[tuple[float, object]]:
    """(vehicle time s, effect on (custom_mode, armed)) of each command sent to the
    vehicle (COMMAND_LONG) at its first accepted COMMAND_ACK, in the order the logger
    sent and received them (log time: its own clock)."""
    sent, acks = (fd.log.topic("/mavlink/out/COMMAND_LONG"),
                  fd.log.topic("/mavlink/in/COMMAND_ACK"))
    if sent is None or acks is None:
        return []
    records = sorted([(w, 0, p, d) for w, p, d in zip(sent.log_ns.tolist(),
                                                      sent.publish_ns.tolist(),
                                                      sent.rows(), strict=True)]
                     + [(w, 1, p, d) for w, p, d in zip(acks.log_ns.tolist(),
                                                        acks.publish_ns.tolist(),
                                                        acks.rows(), strict=True)
                        if source(d) == fd.log.vehicle], key=lambda r: (r[0], r[1]))
    pending: dict[int, dict] = {}
    out = []
    for _, is_ack, pub, d in records:
        cmd = _i(d.get("command"))
        if not is_ack:
            pending[cmd] = d
        elif cmd in pending and _i(d.get("result")) == 0:   # MAV_RESULT_ACCEPTED
            effect = _effect(cmd, pending.pop(cmd))
            if effect is not None:
                out.append((pub * _NS, effect))
    return out


def _commanded_at(commanded, before, after, t_from: float, t_to: float) -> float | None:
    """When the accepted commands in (t_from, t_to] took the vehicle from ``before`` to
    ``after`` (the first of them that changed it), or None if they do not lead there."""
    if before is None:
        return None
    state, first = before, None
    for t, effect in commanded:
        if not t_from < t <= t_to:
            continue
        new = effect(state)
        if new != state:
            first = t if first is None else first
            state = new
            if state == after:
                return first
    return None


def _home(fd: FlightData) -> None:
    rows = fd.log.decoded("/mavlink/in/HOME_POSITION")
    for r in rows:
        home = (_f(r.get("latitude")) * 1e-7, _f(r.get("longitude")) * 1e-7,
                _f(r.get("altitude")) * 1e-3)
        if all(math.isfinite(x) for x in home):
            fd.home = home
            return


def _truth(fd: FlightData) -> None:
    topic = fd.log.topic("/mavlink/in/SIM_STATE")
    if topic is None:
        fd.missing["truth"] = "no SIM_STATE in the log (not a simulator, or not streamed)"
        return
    if fd.home is None:
        fd.missing["truth"] = "SIM_STATE without a HOME_POSITION to put it in local NED"
        return
    cols = _columns(topic, *_TRUTH)
    t = np.array(topic.publish_ns, dtype=float) * _NS
    # Two truths with one inferred stamp: the later one's own stamped messages were lost;
    # keep the first, whose stamp is its own.
    keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
    cols = cols[keep]
    pos = np.empty((len(cols), 3))
    for k, (lat_i, lon_i, lat, lon, alt) in enumerate(_rows(cols[:, :5])):
        lat = lat_i * 1e-7 if math.isfinite(lat_i) and lat_i else lat
        lon = lon_i * 1e-7 if math.isfinite(lon_i) and lon_i else lon
        pos[k] = global_to_ned(lat, lon, alt, *fd.home)
    fd.sources["truth"] = "SIM_STATE (the simulator's truth) around HOME_POSITION"
    fd.truth = Series.clean(t[keep], {"pos": pos,
                                "vel": cols[:, 5:8], "att": cols[:, 8:11],
                                "specific_force": cols[:, 11:14]})


def _estimate(fd: FlightData) -> None:
    lp = fd.log.topic("/mavlink/in/LOCAL_POSITION_NED")
    if lp is None:
        fd.missing["estimate"] = "no LOCAL_POSITION_NED in the log"
    else:
        cols = _columns(lp, *_LOCAL_POSITION)
        fd.estimate = Series.clean(cols[:, 0] / 1000.0, {"pos": cols[:, 1:4],
                                                          "vel": cols[:, 4:7]})
        fd.sources["estimate"] = "LOCAL_POSITION_NED"
    at = fd.log.topic("/mavlink/in/ATTITUDE")
    if at is not None:
        cols = _columns(at, *_ATTITUDE)
        fd.attitude = Series.clean(cols[:, 0] / 1000.0, {"att": cols[:, 1:4]})
        fd.sources["attitude"] = "ATTITUDE"
    od = fd.log.topic("/mavlink/in/ODOMETRY")
    if od is None:
        fd.missing["sigma"] = "no ODOMETRY in the log: the EKF's own uncertainty is unknown"
        return
    cols = _columns(od, *_ODOMETRY)
    t = cols[:, 0] / 1e6
    with np.errstate(invalid="ignore"):
        fd.sigma = Series.clean(t, {"pos": np.sqrt(cols[:, 1:4]), "att": np.sqrt(cols[:, 4:7]),
                              "vel": np.sqrt(cols[:, 7:10])})


def _setpoints(fd: FlightData) -> None:
    sp = fd.log.topic("/mavlink/out/SET_POSITION_TARGET_LOCAL_NED")
    if sp is None:
        fd.missing["setpoints"] = "no setpoints sent in the log"
        return
    cols = _columns(sp, *_SETPOINT)
    fd.setpoints = Series.clean(cols[:, 0] / 1000.0,
                          {"wall_s": np.array(sp.log_ns, float) * _NS,
                           "pos": cols[:, 1:4]})


#: SET_POSITION_TARGET_LOCAL_NED / POSITION_TARGET_LOCAL_NED type_mask bits
_IGNORE_X, _IGNORE_Y, _IGNORE_Z, _IGNORE_YAW = 1, 2, 4, 1024
#: ATTITUDE_TARGET type_mask: the attitude is ignored (a rates-only target)
_IGNORE_ATTITUDE = 128


def _masked_positions(topic) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time s [N], position [N, 3], yaw [N]) of position targets, NaN where the type mask
    ignores them."""
    cols = _columns(topic, *_TARGET)
    pos, yaw = cols[:, 1:4].copy(), cols[:, 4].copy()
    mask = np.array([_i(v, 0) for v in topic.values("type_mask")], dtype=np.int64)
    for axis, bit in enumerate((_IGNORE_X, _IGNORE_Y, _IGNORE_Z)):
        pos[(mask & bit) != 0, axis] = math.nan
    yaw[(mask & _IGNORE_YAW) != 0] = math.nan
    return cols[:, 0] / 1000.0, pos, yaw


#: ``sources["position_setpoints"]`` of the stream sent to the vehicle (which it flies in
#: OFFBOARD only: ``setpoint_tracking``)
SENT_SETPOINTS = "SET_POSITION_TARGET_LOCAL_NED (sent to the vehicle)"


def _targets(fd: FlightData) -> None:
    """Position targets (sent, else reported by the vehicle) and attitude targets."""
    for topic, what in (("/mavlink/out/SET_POSITION_TARGET_LOCAL_NED", SENT_SETPOINTS),
                        ("/mavlink/in/POSITION_TARGET_LOCAL_NED",
                         "POSITION_TARGET_LOCAL_NED (the vehicle's report)")):
        t = fd.log.topic(topic)
        if t is None:
            continue
        t_s, pos, yaw = _masked_positions(t)
        fd.position_targets = Series.clean(t_s, {"pos": pos, "yaw": yaw})
        fd.sources["position_setpoints"] = what
        break
    at = fd.log.topic("/mavlink/in/ATTITUDE_TARGET")
    if at is not None:
        cols = _columns(at, *_ATTITUDE_TARGET)
        q = cols[:, 1:5].copy()
        mask = np.array([_i(v, 0) for v in at.values("type_mask")], dtype=np.int64)
        q[(mask & _IGNORE_ATTITUDE) != 0] = math.nan
        fd.attitude_targets = Series.clean(cols[:, 0] / 1000.0,
                                           {"att": euler_from_quaternion(q)})
        fd.sources["attitude_setpoints"] = "ATTITUDE_TARGET"


def euler_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad, ZYX) of Hamilton quaternions [N, 4] (w, x, y, z)."""
    w, x, y, z = (q[:, k] for k in range(4))
    with np.errstate(invalid="ignore"):
        roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


_AUTOPILOTS = {12: "PX4", 3: "ArduPilot", 0: "generic"}


def _info(fd: FlightData) -> None:
    """The vehicle (HEARTBEAT) and its software (AUTOPILOT_VERSION), when logged."""
    hb = fd.log.topics.get("/mavlink/in/HEARTBEAT")
    for d in (hb.rows() if hb is not None else ()):
        if source(d) == fd.log.vehicle:
            fd.info["vehicle"] = (f"{_AUTOPILOTS.get(_i(d.get('autopilot')), 'autopilot')}"
                                  f" (MAV_TYPE {d.get('type')}), system {fd.log.vehicle[0]}")
            break
    av = fd.log.topics.get("/mavlink/in/AUTOPILOT_VERSION")
    for d in (av.rows() if av is not None else ()):
        v = _i(d.get("flight_sw_version"))
        if v is not None:
            fd.info["software"] = release_name(v)
            break


def release_name(v: int) -> str:
    """A PX4 release number (0xMMmmPPTT: major, minor, patch, type) as "v1.15.0"; the
    type is MAVLink's FIRMWARE_VERSION_TYPE (0 dev, 64 alpha, 128 beta, 192 rc, 255
    official)."""
    kind = v & 0xFF
    tag = ("" if kind == 255 else " (dev)" if kind < 64 else " (alpha)" if kind < 128
           else " (beta)" if kind < 192 else " (rc)")
    return f"v{v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF}{tag}"
