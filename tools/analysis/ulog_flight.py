"""The series of a PX4 ULog (``ulog_reader``) as the analysis's ``FlightData``.

Times are PX4's clock in seconds: the ULog's ``timestamp`` / ``timestamp_sample`` (µs since
PX4's boot, ``hrt_absolute_time``), the clock our MCAP's publish_time counts for the same
vehicle (the MAVLink stamps PX4 sends, ``bridge.stamps``), so a ULog and our log of one
flight line up to the millisecond. A log stamped with the Unix time instead (a SITL in
lockstep with Gazebo Classic: stamps past ``UNIX_STAMPS_US``) is counted from its start.
Positions are PX4's local NED (m) around the EKF's origin. Where each series comes from:

- estimate: ``vehicle_local_position`` (x, y, z, vx, vy, vz at ``timestamp_sample``); its
  1-sigma from ``eph`` (north and east) and ``epv`` (down), ``evh`` / ``evv`` for velocity;
- attitude: ``vehicle_attitude``'s quaternion as roll, pitch, yaw (ZYX);
- truth (PX4 SITL only): ``vehicle_local_position_groundtruth`` with
  ``vehicle_attitude_groundtruth`` interpolated onto it; its horizontal frame is moved onto
  the estimate's when their origins (``ref_lat`` / ``ref_lon``) differ (PX4's map
  projection, ``planner.geodetic``); vertically both count from the same ground;
- position setpoints: ``trajectory_setpoint`` (what the flight task asked the position
  controller for), else ``vehicle_local_position_setpoint``; NaN where an axis is not set;
- attitude setpoints: ``vehicle_attitude_setpoint`` (``q_d``, else the older
  ``roll_body`` / ``pitch_body`` / ``yaw_body``);
- modes: ``vehicle_status`` (``nav_state``, ``arming_state``), PX4's names
  (``flight_modes``); landed: ``vehicle_land_detected``; failsafes:
  ``vehicle_status.failsafe`` and the ``failsafe_flags`` that became set;
- events: the log's text messages (``logged_messages``, tagged ones too) and PX4's events
  (``event``), decoded with the definitions the log carries (pyulog's ``PX4Events``;
  nothing is downloaded: an event the log has no definition for is shown by its id).

A topic the log lacks leaves its series None with the reason in ``missing``.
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

_US = 1e-6
#: ULog text message levels (the syslog levels) shown as warnings or worse
_LEVELS = {0: "fatal", 1: "fatal", 2: "fatal", 3: "error", 4: "warning", 5: "info",
           6: "info", 7: "debug"}


def _dataset(ulog, name: str):
    """The first instance of topic ``name``'s columns, or None."""
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return d.data
    for d in ulog.data_list:
        if d.name == name:
            return d.data
    return None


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
        t = data.get("timestamp_sample") if key is None else data[key]
        if t is None or not np.any(t):
            t = data["timestamp"]
        return (np.asarray(t, dtype=np.int64) - self.start_us).astype(float) * _US

    def of(self, stamp_us) -> float:
        return (int(stamp_us) - self.start_us) * _US


def _cols(data: dict, *names: str) -> np.ndarray:
    """The columns ``names`` [N, k]; a column the topic lacks is NaN (its figures drop)."""
    n = len(data["timestamp"])
    return np.column_stack([np.asarray(data[k], dtype=float) if k in data
                            else np.full(n, math.nan) for k in names]).reshape(n, len(names))


def _absent(fd: FlightData, data: dict, topic: str, *names: str) -> bool:
    """Whether every one of ``names`` is absent from ``topic``; the absent ones are named
    in ``missing`` (the figures made from them are not computed)."""
    gone = [k for k in names if k not in data]
    if gone:
        fd.missing[f"{topic} fields"] = (f"{topic} has no {', '.join(gone)}: the figures "
                                         "made from them are not computed")
    return len(gone) == len(names)


def _quaternion(data: dict, prefix: str) -> np.ndarray | None:
    names = [f"{prefix}[{k}]" for k in range(4)]
    return _cols(data, *names) if all(n in data for n in names) else None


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


def _estimate(fd: FlightData, ulog, clock: _Clock) -> None:
    lp = _dataset(ulog, "vehicle_local_position")
    if lp is None:
        fd.missing["estimate"] = "no vehicle_local_position in the log"
    elif _absent(fd, lp, "vehicle_local_position", "x", "y", "z", "vx", "vy", "vz"):
        fd.missing["estimate"] = "vehicle_local_position has no position or velocity"
    else:
        _absent(fd, lp, "vehicle_local_position", "x", "y", "z", "vx", "vy", "vz", "eph",
                "epv", "evh", "evv")
        t = clock(lp)
        fd.estimate = Series.clean(t, {"pos": _cols(lp, "x", "y", "z"),
                                       "vel": _cols(lp, "vx", "vy", "vz")})
        sig = {"pos": _cols(lp, "eph", "eph", "epv"), "vel": _cols(lp, "evh", "evh", "evv"),
               "att": np.full((len(t), 3), math.nan)}
        fd.sigma = Series.clean(t, sig)
        fd.sources["estimate"] = "vehicle_local_position"
        fd.sources["sigma"] = "vehicle_local_position (eph, epv, evh, evv)"
    att = _dataset(ulog, "vehicle_attitude")
    q = _quaternion(att, "q") if att is not None else None
    if q is None:
        fd.missing["attitude"] = "no vehicle_attitude quaternion in the log"
    else:
        fd.attitude = Series.clean(clock(att), {"att": euler_from_quaternion(q)})
        fd.sources["attitude"] = "vehicle_attitude"


def _last_finite(a) -> float:
    a = np.asarray(a, dtype=float)
    ok = np.flatnonzero(np.isfinite(a))
    return float(a[ok[-1]]) if len(ok) else math.nan


def _truth(fd: FlightData, ulog, clock: _Clock) -> None:
    gt = _dataset(ulog, "vehicle_local_position_groundtruth")
    if gt is None:
        fd.missing["truth"] = ("no vehicle_local_position_groundtruth: a real vehicle's "
                               "log (or a SITL that does not log ground truth)")
        return
    if _absent(fd, gt, "vehicle_local_position_groundtruth", "x", "y", "z", "vx", "vy",
               "vz"):
        fd.missing["truth"] = "vehicle_local_position_groundtruth has no position"
        return
    t = clock(gt)
    pos = _cols(gt, "x", "y", "z")
    lp = _dataset(ulog, "vehicle_local_position")
    note = ""
    if lp is not None and "ref_lat" in gt and "ref_lat" in lp:
        ref_gt = (_last_finite(gt["ref_lat"]), _last_finite(gt["ref_lon"]))
        ref_est = (_last_finite(lp["ref_lat"]), _last_finite(lp["ref_lon"]))
        if all(map(math.isfinite, ref_gt + ref_est)) and ref_gt != ref_est:
            # The two frames' origins differ: the truth's N/E into the estimate's frame.
            lat, lon, _ = ned_to_global(0.0, 0.0, 0.0, ref_gt[0], ref_gt[1], 0.0)
            dn, de, _ = global_to_ned(lat, lon, 0.0, ref_est[0], ref_est[1], 0.0)
            pos[:, 0] += dn
            pos[:, 1] += de
            note = f" (its origin moved onto the estimate's: {dn:+.3f} m N, {de:+.3f} m E)"
    att = np.full((len(t), 3), math.nan)
    ag = _dataset(ulog, "vehicle_attitude_groundtruth")
    q = _quaternion(ag, "q") if ag is not None else None
    if q is not None and len(q) > 1:
        eul = euler_from_quaternion(q)
        ta = clock(ag)
        for k in range(3):
            ang = np.unwrap(eul[:, k])
            att[:, k] = np.interp(t, ta, ang, left=math.nan, right=math.nan)
        att = (att + np.pi) % (2 * np.pi) - np.pi
    fd.truth = Series.clean(t, {"pos": pos, "vel": _cols(gt, "vx", "vy", "vz"), "att": att,
                                "specific_force": np.full((len(t), 3), math.nan)})
    fd.sources["truth"] = ("vehicle_local_position_groundtruth"
                           + (", vehicle_attitude_groundtruth" if q is not None else "")
                           + note)


def _setpoints(fd: FlightData, ulog, clock: _Clock) -> None:
    ts = _dataset(ulog, "trajectory_setpoint")
    name = "trajectory_setpoint"
    if ts is not None:
        keys = ("position[0]", "position[1]", "position[2]") if "position[0]" in ts \
            else ("x", "y", "z")
    else:
        ts, name, keys = _dataset(ulog, "vehicle_local_position_setpoint"), \
            "vehicle_local_position_setpoint", ("x", "y", "z")
    if ts is None or not all(k in ts for k in keys):
        fd.missing["position_setpoints"] = ("no trajectory_setpoint or "
                                            "vehicle_local_position_setpoint in the log")
    else:
        yaw = np.asarray(ts["yaw"], float) if "yaw" in ts else np.full(len(ts["timestamp"]),
                                                                       math.nan)
        fd.position_targets = Series.clean(clock(ts), {"pos": _cols(ts, *keys), "yaw": yaw})
        fd.sources["position_setpoints"] = name
    att = _dataset(ulog, "vehicle_attitude_setpoint")
    if att is None:
        fd.missing["attitude_setpoints"] = "no vehicle_attitude_setpoint in the log"
        return
    q = _quaternion(att, "q_d")
    if q is not None and np.isfinite(q).all(axis=1).any():
        eul = euler_from_quaternion(q)
    elif all(k in att for k in ("roll_body", "pitch_body", "yaw_body")):
        eul = _cols(att, "roll_body", "pitch_body", "yaw_body")
    else:
        fd.missing["attitude_setpoints"] = "vehicle_attitude_setpoint has no attitude"
        return
    fd.attitude_targets = Series.clean(clock(att), {"att": eul})
    fd.sources["attitude_setpoints"] = "vehicle_attitude_setpoint"


def _modes(fd: FlightData, ulog, clock: _Clock) -> None:
    vs = _dataset(ulog, "vehicle_status")
    if vs is None or "nav_state" not in vs:
        fd.missing["modes"] = "no vehicle_status in the log: no mode timeline"
        return
    if "arming_state" not in vs:
        fd.missing["modes"] = ("vehicle_status has no arming_state: no mode timeline "
                               "(flight time, the counted spans)")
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
    ld = _dataset(ulog, "vehicle_land_detected")
    if ld is not None and "landed" in ld:
        tl = clock(ld, "timestamp")
        for k, v in enumerate(np.asarray(ld["landed"]) != 0):
            if not fd.landed or fd.landed[-1][1] != bool(v):
                fd.landed.append((float(tl[k]), bool(v)))
        fd.sources["landed"] = "vehicle_land_detected (landed)"
    if "failsafe" in vs:
        fs = np.asarray(vs["failsafe"], int) != 0
        for k in range(len(t)):
            if fs[k] != (fs[k - 1] if k else False):
                fd.events.append((float(t[k]), "warning" if fs[k] else "info",
                                  "vehicle: failsafe " + ("active" if fs[k] else "cleared")))
    flags = _dataset(ulog, "failsafe_flags")
    if flags is not None:
        tf = clock(flags, "timestamp")
        nav_then = nav[np.clip(np.searchsorted(t, tf, side="right") - 1, 0, len(nav) - 1)]
        for key, col in flags.items():
            if key in ("timestamp",) or key.startswith("mode_req") or \
                    np.asarray(col).dtype.kind not in "bui":
                continue
            on = np.asarray(col) != 0
            req = flags.get(_MODE_REQUIREMENT.get(key, ""))
            # rises after the first sample: the state at boot (no estimate yet) is not one
            rises = np.flatnonzero(on[1:] & ~on[:-1]) + 1
            for k in rises:
                mode = int(nav_then[k])
                if req is not None and mode < 32 and not int(req[k]) >> mode & 1:
                    # a condition the mode flown does not need: no failsafe (the offboard
                    # signal lost once the companion stops streaming in HOLD)
                    fd.events.append((float(tf[k]), "info", f"vehicle: {key} set, not "
                                      f"needed in {nav_state_name(mode)}"))
                    continue
                fd.events.append((float(tf[k]), "failsafe", f"vehicle: failsafe flag {key}"))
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
    fd.info["log_duration_s"] = f"{(ulog.last_timestamp - ulog.start_timestamp) * _US:.3f}"
