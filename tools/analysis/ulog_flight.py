"""The series of a PX4 ULog (``ulog_reader``) as the analysis's ``FlightData``.

Times are PX4's clock in seconds: the ULog's ``timestamp`` / ``timestamp_sample`` (µs since
PX4's boot, ``hrt_absolute_time``), the clock our MCAP's publish_time counts for the same
vehicle (the MAVLink stamps PX4 sends, ``bridge.stamps``), so a ULog and our log of one
flight line up to the millisecond. A log stamped with the Unix time instead (a SITL in
lockstep with Gazebo Classic: stamps past ``UNIX_STAMPS_US``) is counted from its start.
Positions are PX4's local NED (m) around the EKF's origin. Where each series comes from:

- estimate: ``vehicle_local_position`` (x, y, z, vx, vy, vz at ``timestamp_sample``, at
  ``timestamp`` before PX4 v1.12); its 1-sigma from ``eph`` (north and east) and ``epv``
  (down), ``evh`` / ``evv`` for velocity;
- attitude: ``vehicle_attitude``'s quaternion as roll, pitch, yaw (ZYX); a row that is
  not a unit quaternion is not an attitude;
- truth (PX4 SITL only): ``vehicle_local_position_groundtruth`` with
  ``vehicle_attitude_groundtruth`` interpolated onto it; its horizontal frame is moved onto
  the estimate's when their origins (``ref_lat`` / ``ref_lon``) differ (PX4's map
  projection, ``planner.geodetic``); vertically both count from the same ground;
- position setpoints: ``trajectory_setpoint`` (what the flight task asked the position
  controller for: ``position[3]``, or ``x y z`` before PX4 v1.14), else
  ``vehicle_local_position_setpoint`` (before v1.9 the only one); NaN where an axis is
  not set;
- attitude setpoints: ``vehicle_attitude_setpoint`` (``q_d`` where valid, else the
  older ``roll_body`` / ``pitch_body`` / ``yaw_body``);
- modes: ``vehicle_status`` (``nav_state``, ``arming_state``), PX4's names
  (``flight_modes``); landed: ``vehicle_land_detected``; failsafes:
  ``vehicle_status.failsafe`` and the ``failsafe_flags`` that became set;
- events: the log's text messages (``logged_messages``, tagged ones too) and PX4's events
  (``event``), decoded with the definitions the log carries (pyulog's ``PX4Events``;
  nothing is downloaded: an event the log has no definition for is shown by its id).

A topic the log lacks leaves its series None with the reason in ``missing``; a field it
lacks (another PX4 release's topic, ``ulog_fields``) drops the figures it feeds, named
there too. ``TOPICS`` are all the topics read: the reader need load no other
(``ulog_reader.read_ulog``), and reading one not listed is a programming error.
"""

from __future__ import annotations

import math

import numpy as np

from planner.geodetic import global_to_ned, ned_to_global
from tools.analysis.flight_data import FlightData, Series, euler_from_quaternion, release_name
from tools.analysis.flight_modes import (
    ARMING_STATE_ARMED,
    POSITION_NAV_STATES,
    ModeChange,
    nav_state_name,
)
from tools.analysis.log_reader import RecoveredLog
from tools.analysis.ulog_fields import (
    EULER_SETPOINT,
    SETPOINT_FIELDS,
    absent,
    columns,
    quaternions,
    stamps_key,
)

_US = 1e-6
#: ULog text message levels (the syslog levels) shown as warnings or worse
_LEVELS = {0: "fatal", 1: "fatal", 2: "fatal", 3: "error", 4: "warning", 5: "info",
           6: "info", 7: "debug"}


#: every topic this module reads
TOPICS = frozenset({
    "vehicle_local_position", "vehicle_attitude", "vehicle_local_position_groundtruth",
    "vehicle_attitude_groundtruth", *(name for name, _ in SETPOINT_FIELDS),
    "vehicle_attitude_setpoint", "vehicle_status", "vehicle_land_detected",
    "failsafe_flags", "event"})


def _dataset(ulog, name: str):
    """The first instance of topic ``name``'s columns, or None."""
    if name not in TOPICS:
        raise KeyError(f"{name} is read but not in TOPICS: a filtered read lacks it")
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return d.data
    for d in ulog.data_list:
        if d.name == name:
            return d.data
    return None


#: the 1-sigma fields of vehicle_local_position (N and E, D; velocity likewise)
SIGMA_FIELDS = ("eph", "epv", "evh", "evv")
#: ULog stamps (µs) past this (~31.7 years of uptime) are the Unix time, not a boot time
UNIX_STAMPS_US = 10**15


class _Clock:
    """ULog stamps (µs) as seconds: since PX4's boot, or since the log's start when the
    stamps are the Unix time."""

    def __init__(self, start_us: int) -> None:
        self.unix = int(start_us) >= UNIX_STAMPS_US
        self.start_us = int(start_us) if self.unix else 0

    @property
    def name(self) -> str:
        return ("s since the log's start (its stamps are the Unix time)" if self.unix else
                "s since PX4's boot (the ULog's own stamps; our MCAP's publish_time)")

    def __call__(self, data: dict, key: str | None = None) -> np.ndarray:
        t = data[key or stamps_key(data)]
        return (np.asarray(t, dtype=np.int64) - self.start_us).astype(float) * _US

    def of(self, stamp_us) -> float:
        return (int(stamp_us) - self.start_us) * _US


def load_ulog_flight(ulog, log: RecoveredLog) -> FlightData:
    """The series of ``ulog``; what cannot be built is named in ``missing``."""
    fd = FlightData(log)
    clock = _Clock(ulog.start_timestamp)
    fd.missing["reference"] = ("a PX4 log has no minimum-time plan: tracking is against "
                               "the vehicle's own setpoints")
    fd.sources["time"] = clock.name
    _estimate(fd, ulog, clock)
    _truth(fd, ulog, clock)
    _setpoints(fd, ulog, clock)
    _modes(fd, ulog, clock)
    _events(fd, ulog, clock)
    _info(fd, ulog)
    return fd


def _topic(fd: FlightData, ulog, name: str, key: str, why: str) -> dict | None:
    """Topic ``name``'s columns, what its missing fields drop named in ``missing``
    (``ulog_fields``); None without the topic, ``why`` then in ``missing[key]``."""
    data = _dataset(ulog, name)
    if data is None:
        fd.missing[key] = why
        return None
    gone = absent(name, data)
    if gone:
        fd.missing[f"{name} fields"] = gone
    return data


def _at(data: dict) -> str:
    return f"at {stamps_key(data)}"


def _estimate(fd: FlightData, ulog, clock: _Clock) -> None:
    lp = _topic(fd, ulog, "vehicle_local_position", "estimate",
                "no vehicle_local_position in the log")
    if lp is not None and not any(k in lp for k in ("x", "y", "z", "vx", "vy", "vz")):
        fd.missing["estimate"] = "vehicle_local_position has no position or velocity"
    elif lp is not None:
        t = clock(lp)
        fd.estimate = Series.clean(t, {"pos": columns(lp, "x", "y", "z"),
                                       "vel": columns(lp, "vx", "vy", "vz")})
        sig = {"pos": columns(lp, "eph", "eph", "epv"),
               "vel": columns(lp, "evh", "evh", "evv"), "att": np.full((len(t), 3), math.nan)}
        fd.sigma = Series.clean(t, sig)
        fd.sources["estimate"] = f"vehicle_local_position ({_at(lp)})"
        fd.sources["sigma"] = (f"vehicle_local_position "
                               f"({', '.join(k for k in SIGMA_FIELDS if k in lp)})")
    att = _dataset(ulog, "vehicle_attitude")
    q = quaternions(att, "q") if att is not None else None
    if q is None:
        fd.missing["attitude"] = ("no vehicle_attitude quaternion in the log: no tilt, "
                                  "attitude tracking or attitude estimation error")
    else:
        fd.attitude = Series.clean(clock(att), {"att": euler_from_quaternion(q)})
        fd.sources["attitude"] = f"vehicle_attitude ({_at(att)})"


def _last_finite(a) -> float:
    a = np.asarray(a, dtype=float)
    ok = np.flatnonzero(np.isfinite(a))
    return float(a[ok[-1]]) if len(ok) else math.nan


def _onto_estimate(fd: FlightData, gt: dict, lp: dict | None, pos: np.ndarray) -> str:
    """Move the truth's N/E (``pos``, in place) onto the estimate's frame where the two
    origins (``ref_lat`` / ``ref_lon``) differ; what was done, for ``sources``."""
    if lp is None:
        return ""
    if not all(k in d for d in (gt, lp) for k in ("ref_lat", "ref_lon")):
        fd.missing["truth origin"] = ("vehicle_local_position or its ground truth has no "
                                      "ref_lat / ref_lon: the truth is compared in its own "
                                      "frame, whose origin can differ from the estimate's")
        return ""
    ref_gt = (_last_finite(gt["ref_lat"]), _last_finite(gt["ref_lon"]))
    ref_est = (_last_finite(lp["ref_lat"]), _last_finite(lp["ref_lon"]))
    if not all(map(math.isfinite, ref_gt + ref_est)) or ref_gt == ref_est:
        return ""
    lat, lon, _ = ned_to_global(0.0, 0.0, 0.0, ref_gt[0], ref_gt[1], 0.0)
    dn, de, _ = global_to_ned(lat, lon, 0.0, ref_est[0], ref_est[1], 0.0)
    pos[:, 0] += dn
    pos[:, 1] += de
    return f" (its origin moved onto the estimate's: {dn:+.3f} m N, {de:+.3f} m E)"


def _truth(fd: FlightData, ulog, clock: _Clock) -> None:
    gt = _topic(fd, ulog, "vehicle_local_position_groundtruth", "truth",
                "no vehicle_local_position_groundtruth: a real vehicle's log (or a SITL "
                "that does not log ground truth)")
    if gt is None:
        return
    if not all(k in gt for k in ("x", "y", "z")):
        fd.missing["truth"] = "vehicle_local_position_groundtruth has no position"
        return
    t = clock(gt)
    pos = columns(gt, "x", "y", "z")
    note = _onto_estimate(fd, gt, _dataset(ulog, "vehicle_local_position"), pos)
    att = np.full((len(t), 3), math.nan)
    ag = _dataset(ulog, "vehicle_attitude_groundtruth")
    q = quaternions(ag, "q") if ag is not None else None
    if q is None:
        fd.missing["truth attitude"] = ("no vehicle_attitude_groundtruth quaternion: no "
                                        "attitude estimation error")
    elif len(q) > 1:
        eul = euler_from_quaternion(q)
        ta = clock(ag)
        for k in range(3):
            ang = np.unwrap(eul[:, k])
            att[:, k] = np.interp(t, ta, ang, left=math.nan, right=math.nan)
        att = (att + np.pi) % (2 * np.pi) - np.pi
    fd.truth = Series.clean(t, {"pos": pos, "vel": columns(gt, "vx", "vy", "vz"),
                                "att": att, "specific_force": np.full((len(t), 3), math.nan)})
    fd.sources["truth"] = (f"vehicle_local_position_groundtruth ({_at(gt)})"
                           + (", vehicle_attitude_groundtruth" if q is not None else "")
                           + note)


def _setpoints(fd: FlightData, ulog, clock: _Clock) -> None:
    for name, keys in SETPOINT_FIELDS:
        ts = _dataset(ulog, name)
        if ts is not None and all(k in ts for k in keys):
            yaw = columns(ts, "yaw")[:, 0]
            fd.position_targets = Series.clean(clock(ts), {"pos": columns(ts, *keys),
                                                           "yaw": yaw})
            fd.sources["position_setpoints"] = name
            break
    else:
        fd.missing["position_setpoints"] = ("no trajectory_setpoint or "
                                            "vehicle_local_position_setpoint position in "
                                            "the log")
    att = _dataset(ulog, "vehicle_attitude_setpoint")
    if att is None:
        fd.missing["attitude_setpoints"] = "no vehicle_attitude_setpoint in the log"
        return
    q = quaternions(att, "q_d", valid="q_d_valid")
    eul = np.full((len(att["timestamp"]), 3), math.nan) if q is None else \
        euler_from_quaternion(q)
    unset = ~np.isfinite(eul).all(axis=1)
    if unset.any() and all(k in att for k in EULER_SETPOINT):
        eul[unset] = columns(att, *EULER_SETPOINT)[unset]
    if not np.isfinite(eul).all(axis=1).any():
        fd.missing["attitude_setpoints"] = ("vehicle_attitude_setpoint has no attitude (no "
                                            "valid q_d, no roll_body / pitch_body / "
                                            "yaw_body)")
        return
    fd.attitude_targets = Series.clean(clock(att), {"att": eul})
    fd.sources["attitude_setpoints"] = "vehicle_attitude_setpoint"


def _modes(fd: FlightData, ulog, clock: _Clock) -> None:
    vs = _topic(fd, ulog, "vehicle_status", "modes",
                "no vehicle_status in the log: no mode timeline")
    if vs is None:
        return
    if "nav_state" not in vs or "arming_state" not in vs:
        fd.missing["modes"] = ("vehicle_status has no nav_state or arming_state: no mode "
                               "timeline (flight time, the counted spans)")
        return
    t = clock(vs, "timestamp")
    nav = np.asarray(vs["nav_state"], int)
    armed = np.asarray(vs["arming_state"], int) == ARMING_STATE_ARMED
    last = None
    for k in range(len(t)):
        state = (int(nav[k]), bool(armed[k]))
        if state != last:
            name = nav_state_name(state[0])
            fd.modes.append(ModeChange(float(t[k]), name, state[1],
                                       state[0] in POSITION_NAV_STATES))
            fd.events.append((float(t[k]), "mode", f"vehicle: {name}, "
                              f"{'armed' if state[1] else 'disarmed'}"))
            last = state
    fd.sources["modes"] = "vehicle_status (nav_state, arming_state)"
    _landed(fd, ulog, clock)
    if "failsafe" in vs:
        fs = np.asarray(vs["failsafe"], int) != 0
        for k in range(len(t)):
            if fs[k] != (fs[k - 1] if k else False):
                fd.events.append((float(t[k]), "warning" if fs[k] else "info",
                                  "vehicle: failsafe " + ("active" if fs[k] else "cleared")))
    _failsafe_flags(fd, ulog, clock, t, nav)


def _landed(fd: FlightData, ulog, clock: _Clock) -> None:
    ld = _topic(fd, ulog, "vehicle_land_detected", "landed",
                "no vehicle_land_detected in the log: tracking counts the ground too")
    if ld is not None and "landed" in ld:
        tl = clock(ld, "timestamp")
        for k, v in enumerate(np.asarray(ld["landed"]) != 0):
            if not fd.landed or fd.landed[-1][1] != bool(v):
                fd.landed.append((float(tl[k]), bool(v)))
        fd.sources["landed"] = "vehicle_land_detected (landed)"


def _failsafe_flags(fd: FlightData, ulog, clock: _Clock, t: np.ndarray,
                    nav: np.ndarray) -> None:
    """The ``failsafe_flags`` that became set (v1.14 on), at ``nav`` (nav_state at
    vehicle_status's times ``t``): a failsafe where the mode flown needs the condition
    (its ``mode_req_*`` bit), else an info event."""
    flags = _dataset(ulog, "failsafe_flags")
    if flags is None:
        return
    tf = clock(flags, "timestamp")
    nav_then = nav[np.clip(np.searchsorted(t, tf, side="right") - 1, 0, len(nav) - 1)]
    unknown = []
    for key, col in flags.items():
        if key in ("timestamp",) or key.startswith("mode_req") or \
                np.asarray(col).dtype.kind not in "bui":
            continue
        on = np.asarray(col) != 0
        req = flags.get(_MODE_REQUIREMENT.get(key, ""))
        # rises after the first sample: the state at boot (no estimate yet) is not one
        rises = np.flatnonzero(on[1:] & ~on[:-1]) + 1
        if key in _MODE_REQUIREMENT and req is None and len(rises):
            unknown.append(f"{_MODE_REQUIREMENT[key]} ({key})")
        for k in rises:
            mode = int(nav_then[k])
            if req is not None and mode < 32 and not int(req[k]) >> mode & 1:
                # a condition the mode flown does not need: no failsafe (the offboard
                # signal lost once the companion stops streaming in HOLD)
                fd.events.append((float(tf[k]), "info", f"vehicle: {key} set, not "
                                  f"needed in {nav_state_name(mode)}"))
                continue
            fd.events.append((float(tf[k]), "failsafe", f"vehicle: failsafe flag {key}"))
    if unknown:
        fd.missing["failsafe_flags fields"] = (
            f"failsafe_flags has no {', '.join(unknown)}: those flags are reported as "
            "failsafes in every mode")
    fd.sources["failsafes"] = ("vehicle_status.failsafe, failsafe_flags (a flag the "
                               "mode flown needs: its mode_req_* bit)")


#: failsafe_flags: a condition -> the mode_req_* bitmask (one bit per nav_state) of the
#: modes that need it (PX4's msg/FailsafeFlags.msg)
_MODE_REQUIREMENT = {
    "angular_velocity_invalid": "mode_req_angular_velocity",
    "attitude_invalid": "mode_req_attitude",
    "local_altitude_invalid": "mode_req_local_alt",
    "local_position_invalid": "mode_req_local_position",
    "local_position_invalid_relaxed": "mode_req_local_position_relaxed",
    "global_position_invalid": "mode_req_global_position",
    "global_position_invalid_relaxed": "mode_req_global_position_relaxed",
    "auto_mission_missing": "mode_req_mission",
    "offboard_control_signal_lost": "mode_req_offboard_signal",
    "home_position_invalid": "mode_req_home_position",
    "manual_control_signal_lost": "mode_req_manual_control",
}


def _events(fd: FlightData, ulog, clock: _Clock) -> None:
    seen = set()
    for msg in list(ulog.logged_messages) + [m for ms in ulog.logged_messages_tagged.values()
                                             for m in ms]:
        level = msg.log_level - 48 if msg.log_level >= 48 else msg.log_level
        text = msg.message.replace("\x1b[32m", "").replace("\x1b[0m", "").strip()
        t = clock.of(msg.timestamp)
        seen.add((round(t, 1), _core(text)))
        fd.events.append((t, _LEVELS.get(level, "info"), "vehicle: " + text))
    try:
        from pyulog.px4_events import PX4Events

        parser = PX4Events()
        parser.set_default_json_definitions_cb(lambda _have: None)  # never download
        for t_us, level, text in parser.get_logged_events(ulog):
            t = clock.of(t_us)
            if (round(t, 1), _core(text)) in seen:
                continue  # the same report as a text message
            fd.events.append((t, level.lower() if level.lower() in ("warning", "error")
                              else "fatal" if level in ("EMERGENCY", "ALERT", "CRITICAL")
                              else "info", "vehicle: " + text))
    except Exception as exc:  # noqa: BLE001 - an undecodable event stream is reported
        fd.missing["events"] = f"PX4 events could not be decoded: {type(exc).__name__}: {exc}"
    fd.events.sort(key=lambda e: e[0])
    fd.sources["events"] = "logged messages, event (PX4 events, the log's definitions)"


def _core(text: str) -> str:
    """A message without its "[module]" prefix, for matching text messages to events."""
    text = text.strip()
    if text.startswith("[") and "]" in text:
        text = text[text.index("]") + 1:]
    return text.strip().lower()


def _info(fd: FlightData, ulog) -> None:
    info = ulog.msg_info_dict
    hw = info.get("ver_hw", "")
    fd.info["vehicle"] = (f"{info.get('sys_name', 'PX4')} on {hw}" if hw
                          else info.get("sys_name", "PX4"))
    rel = info.get("ver_sw_release")
    sw = release_name(int(rel)) if isinstance(rel, int) and rel else ""
    if info.get("ver_sw"):
        sw = f"{sw} ({str(info['ver_sw'])[:8]})".strip()
    if info.get("ver_sw_branch"):
        sw += f", branch {info['ver_sw_branch']}"
    if sw:
        fd.info["software"] = sw
    if "SYS_AUTOSTART" in ulog.initial_parameters:
        fd.info["airframe"] = f"SYS_AUTOSTART {ulog.initial_parameters['SYS_AUTOSTART']}"
    # Flight Review's duration: the last data message's stamp less the header's
    fd.info["log_duration_s"] = f"{(ulog.last_timestamp - ulog.start_timestamp) * _US:.6f}"
