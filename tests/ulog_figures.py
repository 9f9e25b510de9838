"""The analysis's figures of a PX4 ULog computed here without it, from pyulog's columns with
numpy: what the ULog tests check `mintime analyze` against.

Written from PX4's definitions, not from the analysis's code: a state topic
(``vehicle_status``, ``vehicle_land_detected``) holds from each sample to the next; PX4's
position-controlled nav_states (``vehicle_status.msg``) are listed here again; a sample is
at ``timestamp_sample`` where the topic fills it in, else at ``timestamp``; PX4 SITL's
ground truth counts from its own origin (``ref_lat`` / ``ref_lon``), moved here onto the
estimate's with a sphere's arc length (the origins are centimetres apart). Times are PX4's
boot clock (s), or the time since the log's start for stamps that are the Unix time (past
1e15 µs: a SITL in lockstep with Gazebo).
"""

from __future__ import annotations

import numpy as np
from pyulog import ULog

#: nav_states whose controller follows a position setpoint: POSCTL, AUTO_MISSION,
#: AUTO_LOITER, AUTO_RTL, POSITION_SLOW, OFFBOARD, AUTO_TAKEOFF, AUTO_LAND,
#: AUTO_FOLLOW_TARGET, AUTO_PRECLAND, ORBIT, AUTO_VTOL_TAKEOFF
POSITION_NAV = (2, 3, 4, 5, 6, 14, 17, 18, 19, 20, 21, 22)
OFFBOARD_NAV = (14,)
ARMED = 2
EARTH_RADIUS_M = 6371000.0


def topic(ulog: ULog, name: str) -> dict:
    return ulog.get_dataset(name).data


def has(ulog: ULog, name: str) -> bool:
    return any(d.name == name for d in ulog.data_list)


def origin_us(ulog: ULog) -> int:
    return ulog.start_timestamp if ulog.start_timestamp >= 10**15 else 0


def seconds(ulog: ULog, data: dict, key: str | None = None) -> np.ndarray:
    """The samples' times (s): ``key``, else ``timestamp_sample`` where filled in, else
    ``timestamp``."""
    t = data.get("timestamp_sample") if key is None else data[key]
    if t is None or not np.any(t):
        t = data["timestamp"]
    return (t.astype(np.int64) - origin_us(ulog)) * 1e-6


def previous(t_change: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The value last set at or before each t (-1 before the first)."""
    i = np.searchsorted(t_change, t, side="right") - 1
    return np.where(i >= 0, values[np.clip(i, 0, None)], -1)


def state(ulog: ULog, name: str, field: str, t: np.ndarray) -> np.ndarray:
    d = topic(ulog, name)
    return previous(seconds(ulog, d, "timestamp"), d[field].astype(int), t)


def counted(ulog: ULog, t: np.ndarray, navs=POSITION_NAV) -> np.ndarray:
    """Armed, in one of ``navs``, not landed (where the log says) at times t (s)."""
    keep = np.isin(state(ulog, "vehicle_status", "nav_state", t), navs) & \
        (state(ulog, "vehicle_status", "arming_state", t) == ARMED)
    if has(ulog, "vehicle_land_detected"):
        keep &= state(ulog, "vehicle_land_detected", "landed", t) == 0
    return keep


def changes(ulog: ULog) -> list[tuple[float, int, bool]]:
    """(s, nav_state, armed) at each change of vehicle_status."""
    vs = topic(ulog, "vehicle_status")
    out, last = [], None
    t_s = seconds(ulog, vs, "timestamp")
    for t, nav, arm in zip(t_s, vs["nav_state"], vs["arming_state"], strict=True):
        now = (int(nav), int(arm) == ARMED)
        if now != last:
            out.append((float(t), *now))
            last = now
    return out


def flight_time_s(ulog: ULog, end_s: float) -> float:
    """The time armed, the last span to ``end_s``."""
    c = changes(ulog)
    ends = [t for t, _, _ in c[1:]] + [end_s]
    return sum(b - a for (a, _, armed), b in zip(c, ends, strict=True) if armed)


def xyz(data: dict, names=("x", "y", "z")) -> np.ndarray:
    return np.column_stack([data[k] for k in names]).astype(float)


def estimate(ulog: ULog) -> tuple[np.ndarray, np.ndarray]:
    lp = topic(ulog, "vehicle_local_position")
    return seconds(ulog, lp), xyz(lp)


def truth(ulog: ULog) -> tuple[np.ndarray, np.ndarray]:
    """The ground truth's times and position in the estimate's frame."""
    lp = topic(ulog, "vehicle_local_position")
    gt = topic(ulog, "vehicle_local_position_groundtruth")
    lat = lp["ref_lat"][-1]
    dn = np.radians(gt["ref_lat"][-1] - lat) * EARTH_RADIUS_M
    de = np.radians(gt["ref_lon"][-1] - lp["ref_lon"][-1]) * EARTH_RADIUS_M * \
        np.cos(np.radians(lat))
    return seconds(ulog, gt), xyz(gt) + np.array([dn, de, 0.0])


def setpoints(ulog: ULog) -> tuple[np.ndarray, np.ndarray]:
    """trajectory_setpoint's position (``position[3]``, or ``x y z`` before PX4 v1.14),
    else vehicle_local_position_setpoint's."""
    if has(ulog, "trajectory_setpoint"):
        ts = topic(ulog, "trajectory_setpoint")
        names = [f"position[{k}]" for k in range(3)] if "position[0]" in ts else "xyz"
        if all(k in ts for k in names):
            return seconds(ulog, ts, "timestamp"), xyz(ts, names)
    sp = topic(ulog, "vehicle_local_position_setpoint")
    return seconds(ulog, sp, "timestamp"), xyz(sp)


def interpolate(t: np.ndarray, t_ref: np.ndarray, ref: np.ndarray,
                max_gap_s: float = 1.0) -> np.ndarray:
    """ref [M, 3] at t [N]: a sample's own value where one is at t, else linear between
    the two around t; NaN outside them, and between samples over ``max_gap_s`` apart."""
    at = np.searchsorted(t_ref, t)
    exact = (at < len(t_ref)) & (t_ref[np.clip(at, 0, len(t_ref) - 1)] == t)
    hi = np.clip(at, 1, len(t_ref) - 1)
    ok = exact | ((at > 0) & (at < len(t_ref)) & (t_ref[hi] - t_ref[hi - 1] <= max_gap_s))
    out = np.full((len(t), 3), np.nan)
    for k in range(3):
        out[ok, k] = np.interp(t[ok], t_ref, ref[:, k])
    return out


def tracking(t: np.ndarray, pos: np.ndarray, t_ref: np.ndarray, ref: np.ndarray,
             keep: np.ndarray) -> dict:
    """Horizontal and vertical RMS (m), their maxima, and the samples counted."""
    err = pos[keep] - interpolate(t[keep], t_ref, ref)
    err = err[np.isfinite(err).any(axis=1)]
    h = np.hypot(err[:, 0], err[:, 1])
    return {"h": float(np.sqrt(np.mean(h * h))), "v": float(np.sqrt(np.mean(err[:, 2] ** 2))),
            "max": float(np.max(h)), "v_max": float(np.max(np.abs(err[:, 2]))),
            "n": len(err)}


def estimation_error(ulog: ULog) -> np.ndarray:
    """The estimate less the truth (linear at the estimate's times) over the truth's span."""
    t, est = estimate(ulog)
    t_gt, gt = truth(ulog)
    keep = (t >= t_gt[0]) & (t <= t_gt[-1])
    at = np.column_stack([np.interp(t[keep], t_gt, gt[:, k]) for k in range(3)])
    return est[keep] - at


def tilt_deg(ulog: ULog) -> float:
    """The largest angle between the body z axis and the vertical (vehicle_attitude)."""
    att = topic(ulog, "vehicle_attitude")
    qx, qy = att["q[1]"].astype(float), att["q[2]"].astype(float)
    return float(np.degrees(np.max(np.arccos(np.clip(1 - 2 * (qx * qx + qy * qy), -1, 1)))))
