"""The figures of one flight, computed from its series (``flight_data.FlightData``).

Units: m, m/s, rad inside, degrees where a key says ``_deg``; times are plan time (s since
the plan's t = 0) where a key says ``at_s``, else vehicle seconds.

- Tracking: truth (SIM_STATE) and estimate against the reference over the plan window,
  per axis (N, E, D), horizontal and vertical: RMS, max, and when; heading error (yaw
  against the plan's ψ, wrapped; the estimate's from ATTITUDE). The reference is the
  plan or, for a flight replanned in flight, the setpoints it was sent
  (``flown_reference``: each version spliced in as it was flown, not the first plan).
- Estimation: estimate against truth (position, velocity, attitude), the EKF's reported
  1-sigma (ODOMETRY) beside it and the share of samples inside 2 sigma, per axis.
- Segments: planned against flown time. A segment's flown time ends at the closest
  approach of the vehicle to the segment's end configuration (searched within half a
  segment either side of the planned arrival; for the last one, up to 0.5 s past the
  plan's end, before the hold); "miss" is that closest distance, and a configuration
  missed by more than 0.5 m was not reached (no flown time for it or after it).
- Constraints: the flown trajectory against the mission's limits (Table I names): speed
  |v|, flight-path (pitch) angle atan2(-v_d, |v_h|), heading rate d(yaw)/dt, pitch rate and
  acceleration d|v|/dt, the rates as mean slopes over ``window_s`` (a derivative of raw
  30 Hz telemetry is all noise). Angles and angle rates are only meaningful in motion:
  they are checked where the speed is at least 25 % of ``speed_max``; a 2D plan (θ = 0
  by construction) has no pitch checks.
- Link: setpoint rate and jitter (vehicle clock, what the vehicle sees) and the wall-clock
  jitter of sending, telemetry rates and largest gaps per message type, loss from the
  MAVLink sequence numbers of the vehicle's packets.
"""

from __future__ import annotations

import math

import numpy as np

from planner.geodetic import EARTH_RADIUS_M
from tools.analysis.flight_data import FlightData, Series, interpolate
from tools.analysis.topic import NONE

NAV_WAYPOINT = 16   # MAV_CMD_NAV_WAYPOINT

#: Limits checked: (mission key, what, unit factor for display, display unit).
CHECKS = (
    ("speed_max_m_s", "speed", 1.0, "m/s"),
    ("pitch_max_deg", "pitch (flight-path angle)", 1.0, "deg"),
    ("pitch_rate_max_deg_s", "pitch rate", 1.0, "deg/s"),
    ("heading_rate_max_deg_s", "heading rate", 1.0, "deg/s"),
    ("accel_max_m_s2", "acceleration", 1.0, "m/s^2"),
)


#: How far past the plan's end (s) the last configuration's arrival is searched.
LAST_END_SEARCH_S = 0.5

#: A configuration passed farther than this (m) was not reached (a flight that left the
#: plan): its segment has no flown time, nor do the ones after it.
REACHED_WITHIN_M = 0.5

#: Angles and angle rates of the flown path are checked where |v| >= this share of
#: speed_max: below it a mm/s of vertical jitter is a large flight-path angle.
MOVING_SHARE = 0.25

#: The truth's resolution: SIM_STATE lat_int/lon_int are 1e-7 deg, 1.1 cm north and
#: 1.1·cos(lat) cm east. Its uniform rounding error (std q/sqrt(12)) is added to the
#: EKF's sigma before the 2-sigma test, or a mm-accurate estimate would look inconsistent.
TRUTH_RESOLUTION_DEG = 1e-7


def truth_resolution_std_m(fd: FlightData) -> tuple[float, float, float]:
    """Std (m) of the truth's rounding to 1e-7 deg, north and east (down: none)."""
    if fd.home is None:
        return 0.0, 0.0, 0.0
    q_n = math.radians(TRUTH_RESOLUTION_DEG) * EARTH_RADIUS_M
    return (q_n / math.sqrt(12), q_n * math.cos(math.radians(fd.home[0])) / math.sqrt(12),
            0.0)


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if len(x) else math.nan


def _max_at(x: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    ok = np.isfinite(x)
    if not ok.any():
        return math.nan, math.nan
    i = int(np.argmax(np.where(ok, x, -np.inf)))
    return float(x[i]), float(t[i])


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def unwrap(a: np.ndarray) -> np.ndarray:
    """np.unwrap over the finite samples only (one NaN would poison all that follow)."""
    a = np.asarray(a, float)
    out = a.copy()
    ok = np.isfinite(a)
    if ok.any():
        out[ok] = np.unwrap(a[ok])
    return out


def _error_block(err: np.ndarray, t_plan: np.ndarray) -> dict:
    """RMS / max / when for per-axis errors [N, 3], horizontal and vertical."""
    out: dict = {"samples": int(len(t_plan))}
    for i, axis in enumerate("ned"):
        mx, at = _max_at(np.abs(err[:, i]), t_plan)
        out[axis] = {"rms_m": _rms(err[:, i]), "max_m": mx, "max_at_s": at}
    h = np.hypot(err[:, 0], err[:, 1])
    mx, at = _max_at(h, t_plan)
    out["horizontal"] = {"rms_m": _rms(h), "max_m": mx, "max_at_s": at}
    mx, at = _max_at(np.abs(err[:, 2]), t_plan)
    out["vertical"] = {"rms_m": _rms(err[:, 2]), "max_m": mx, "max_at_s": at}
    return out


def in_plan(fd: FlightData, s: Series | None) -> Series | None:
    w = fd.plan_window
    if s is None or w is None:
        return None
    out = s.window(*w)
    return out if len(out) else None


def replanned(fd: FlightData) -> bool:
    """Replanned in flight, with the setpoints it flew in the log."""
    return bool(fd.versions) and fd.position_targets is not None and \
        len(fd.position_targets) > 1


def flown_reference(fd: FlightData, t_vehicle: np.ndarray):
    """Position [N, 3] (vehicle NED, m) and heading [N] (rad) of the reference at vehicle
    times: the plan's or, for a flight replanned in flight, the setpoints it was sent
    (linear between them; NaN across a hole in the stream). From the first splice on,
    the first plan is no longer what the vehicle tracks, and after a pause it runs on
    metres away."""
    t_vehicle = np.asarray(t_vehicle, float)
    if not replanned(fd):
        s, pos = fd.reference(t_vehicle)
        return pos, s.yaw_rad
    sp = fd.position_targets
    return (interpolate(sp, "pos", t_vehicle),
            interpolate(Series(sp.t_s, {"yaw": unwrap(sp["yaw"])}), "yaw", t_vehicle))


def tracking(fd: FlightData) -> dict:
    """Truth and estimate against the reference flown (``flown_reference``), over the
    plan window."""
    out: dict = {}
    if fd.trajectory is None or fd.execution is None:
        return out
    for name, series in (("truth", fd.truth), ("estimate", fd.estimate)):
        s = in_plan(fd, series)
        if s is None:
            continue
        ref_pos, ref_yaw = flown_reference(fd, s.t_s)
        live = np.isfinite(ref_pos).any(axis=1)
        if not live.any():
            continue
        t = s.t_s[live]
        block = _error_block(s["pos"][live] - ref_pos[live], fd.plan_t(t))
        yaw = s["att"][live, 2] if name == "truth" else _yaw_at(fd, t)
        if yaw is not None:
            yaw_err = np.degrees(np.abs(wrap(yaw - ref_yaw[live])))
            mx, at = _max_at(yaw_err, fd.plan_t(t))
            block["heading"] = {"rms_deg": _rms(yaw_err), "max_deg": mx, "max_at_s": at}
        out[name] = block
    return out


def _yaw_at(fd: FlightData, t: np.ndarray) -> np.ndarray | None:
    """The attitude estimate's yaw (rad) at ``t``, or None without one."""
    att = fd.attitude
    if att is None or len(att) < 2:
        return None
    return np.interp(t, att.t_s, unwrap(att["att"][:, 2]), left=np.nan, right=np.nan)


def estimation(fd: FlightData) -> dict:
    """The estimate against the truth, with the EKF's own sigma beside it."""
    if fd.truth is None or fd.estimate is None or len(fd.truth) < 2:
        return {}
    w = fd.plan_window or (float(fd.truth.t_s[0]), float(fd.truth.t_s[-1]))
    est = fd.estimate.window(*w)
    est = est.window(float(fd.truth.t_s[0]), float(fd.truth.t_s[-1]))
    if not len(est):
        return {}
    t = est.t_s
    out: dict = {"window": "plan" if fd.plan_window else "whole log", "samples": len(t)}
    sig = fd.sigma
    for key, est_series, truth_key, unit in (("position", est, "pos", "m"),
                                             ("velocity", est, "vel", "m/s")):
        truth = np.column_stack([np.interp(t, fd.truth.t_s, fd.truth[truth_key][:, i])
                                 for i in range(3)])
        err = est_series[truth_key] - truth
        floor = truth_resolution_std_m(fd) if key == "position" else (0.0, 0.0, 0.0)
        out[key] = _axes(err, t, sig, truth_key, unit, "ned", floor)
    if fd.attitude is not None:
        att = fd.attitude.window(*w).window(float(fd.truth.t_s[0]), float(fd.truth.t_s[-1]))
        if len(att):
            ta = att.t_s
            tr = np.column_stack([np.interp(ta, fd.truth.t_s, unwrap(fd.truth["att"][:, i]))
                                  for i in range(3)])
            err = wrap(att["att"] - tr)
            out["attitude"] = _axes(err, ta, sig, "att", "rad", ("roll", "pitch", "yaw"))
    return out


def _axes(err, t, sig: Series | None, key: str, unit: str, names,
          floor=(0.0, 0.0, 0.0)) -> dict:
    block: dict = {}
    s = None
    if sig is not None and len(sig) >= 2:
        s = np.column_stack([np.interp(t, sig.t_s, sig[key][:, i]) for i in range(3)])
    for i, name in enumerate(names):
        entry = {f"rms_{unit}": _rms(err[:, i]),
                 f"max_{unit}": float(np.nanmax(np.abs(err[:, i])))
                 if np.isfinite(err[:, i]).any() else math.nan}   # an axis with no data: NaN
        if s is not None and np.isfinite(s[:, i]).any():
            ok = np.isfinite(s[:, i]) & np.isfinite(err[:, i])
            entry[f"sigma_mean_{unit}"] = float(np.mean(s[ok, i])) if ok.any() else math.nan
            s_eff = np.sqrt(s[ok, i] ** 2 + floor[i] ** 2)
            entry["inside_2sigma"] = (float(np.mean(np.abs(err[ok, i]) <= 2 * s_eff))
                                      if ok.any() else math.nan)
            if floor[i]:
                entry["truth_resolution_std_m"] = floor[i]
        block[name] = entry
    if unit == "m":
        block[f"rms_3d_{unit}"] = _rms(np.linalg.norm(err, axis=1))
    return block


def segments(fd: FlightData) -> list[dict]:
    """Planned against flown time per segment (closest approach to each end)."""
    traj = fd.trajectory
    if traj is None:
        return []
    out = []
    track = fd.truth if fd.truth is not None else fd.estimate
    source = "truth" if fd.truth is not None else "estimate"
    prev_arrival = 0.0
    segs = traj.segments
    # A flight replanned in flight runs late or early: its arrivals are searched on the
    # plan's times stretched to the flown reference's length.
    stretch = 1.0
    if fd.execution is not None and fd.replanned_end_s is not None and traj.duration_s > 0:
        stretch = max(1.0, (fd.replanned_end_s - fd.execution.t0_vehicle_s)
                      / traj.duration_s)
    for k, seg in enumerate(segs):
        entry = {"segment": k + 1, "start": seg.start, "end": seg.end,
                 "planned_s": seg.duration_s, "flown_s": None, "miss_m": None,
                 "arrival_s": None, "reached": None, "source": source}
        if fd.execution is not None and track is not None and prev_arrival is not None:
            t_end = (seg.t0_s + seg.duration_s) * stretch
            # The last end is searched only just past the plan: after it the vehicle is
            # sent to the end pose and held there, and closes in on it for seconds more.
            after = segs[k + 1].duration_s / 2 if k + 1 < len(segs) else LAST_END_SEARCH_S
            lo, hi = t_end - seg.duration_s * stretch / 2, t_end + after * stretch
            t0 = fd.execution.t0_vehicle_s
            s = track.window(t0 + lo, t0 + hi)
            # Covered: the recovered track reaches past the search window's end (a cut
            # log that stops inside it has not seen the arrival yet).
            covered = len(s) and track.t_s[-1] - t0 >= hi
            end_pos = fd.reference(np.array([t0 + seg.t0_s + seg.duration_s]))[1][0]
            d = np.linalg.norm(s["pos"] - end_pos, axis=1) if covered else np.zeros(0)
            if covered and np.isfinite(d).any():
                i = int(np.nanargmin(d))
                arrival = float(s.t_s[i] - t0)
                reached = bool(d[i] <= REACHED_WITHIN_M)
                entry.update(flown_s=arrival - prev_arrival if reached else None,
                             miss_m=float(d[i]), arrival_s=arrival, reached=reached)
                prev_arrival = arrival if reached else None
            else:
                prev_arrival = None
        out.append(entry)
    return out


def _slope(t: np.ndarray, x: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean slope of x over ``window_s`` centred on a uniform 20 Hz grid."""
    if len(t) < 3 or t[-1] - t[0] < window_s:
        return np.zeros(0), np.zeros(0)
    dt = 0.05
    grid = np.arange(t[0], t[-1], dt)
    xg = np.interp(grid, t, x)
    k = max(1, int(round(window_s / (2 * dt))))
    d = (xg[2 * k:] - xg[:-2 * k]) / (2 * k * dt)
    return grid[k:-k], d


def _quantities(fd: FlightData, t: np.ndarray, v: np.ndarray, yaw: np.ndarray | None,
                moving_speed: float, window_s: float) -> dict:
    """The limited quantities of a motion (vehicle NED velocity ``v`` [N, 3] at vehicle
    times ``t``; heading ``yaw`` [N] rad, or None for the course): key -> (times,
    values)."""
    speed = np.linalg.norm(v, axis=1)
    h = np.hypot(v[:, 0], v[:, 1])
    gamma = np.degrees(np.arctan2(-v[:, 2], h))
    values: dict[str, tuple[np.ndarray, np.ndarray]] = {
        "speed_max_m_s": (t, speed),
        "accel_max_m_s2": _abs(_slope(t, speed, window_s)),
    }
    moving = speed >= moving_speed
    if not fd.plan_is_2d:
        values["pitch_max_deg"] = (t[moving], np.abs(gamma[moving]))
        tg, rate = _slope(t, unwrap(np.radians(gamma)), window_s)
        values["pitch_rate_max_deg_s"] = _moving(tg, np.degrees(np.abs(rate)), t, speed,
                                                 moving_speed, window_s)
    heading = unwrap(yaw) if yaw is not None else unwrap(np.arctan2(v[:, 1], v[:, 0]))
    tg, rate = _slope(t, heading, window_s)
    values["heading_rate_max_deg_s"] = _moving(tg, np.degrees(np.abs(rate)), t, speed,
                                               moving_speed, window_s)
    return values


def constraints(fd: FlightData, window_s: float = 1.0, tolerance: float = 0.01) -> list[dict]:
    """Each limit of the mission: the flown worst value, the excess and where; and the
    plan's own worst of the same quantity, measured the same way on the reference at the
    same times (``plan_worst``, ``plan_violated``). A plan within its bound flown past
    it is the autopilot's tracking, not the planner's: the text says which."""
    lim = fd.limits
    track = fd.truth if fd.truth is not None else fd.estimate
    s = in_plan(fd, track)
    if not lim or s is None or len(s) < 3:
        return []
    t, v = s.t_s, s["vel"]
    moving_speed = MOVING_SHARE * lim.get("speed_max_m_s", 0.0)
    values = _quantities(fd, t, v, s["att"][:, 2] if "att" in s.values else None,
                         moving_speed, window_s)
    ref, _ = fd.reference(t)
    ref_v = np.asarray(ref.vel_m_s, float) * np.array([1.0, 1.0, -1.0])   # z up -> NED
    planned = _quantities(fd, t, ref_v, np.asarray(ref.yaw_rad, float), moving_speed,
                          window_s)
    out = []
    for key, what, _, unit in CHECKS:
        if key not in lim or key not in values:
            continue
        tt, x = values[key]
        limit = lim[key]
        entry = {"limit": key, "quantity": what, "unit": unit, "bound": limit,
                 "worst": None, "at_s": None, "segment": None, "excess": None,
                 "time_over_s": 0.0, "violated": False, "checked_samples": int(len(x)),
                 "plan_worst": None, "plan_violated": False}
        px = planned[key][1]
        if len(px) and np.any(np.isfinite(px)):
            plan_worst = float(np.nanmax(px))
            entry.update(plan_worst=plan_worst,
                         plan_violated=bool(plan_worst > limit * (1 + tolerance)))
        worst, at_v = _max_at(x, tt) if len(x) else (math.nan, math.nan)
        if math.isfinite(worst) and math.isfinite(at_v):
            at = at_v - fd.execution.t0_vehicle_s
            over = x > limit * (1 + tolerance)
            dt_sample = float(np.median(np.diff(tt))) if len(tt) > 1 else 0.0
            entry.update(worst=worst, at_s=at, excess=worst - limit,
                         segment=int(fd.trajectory.sample(min(max(at, 0.0),
                                                              fd.trajectory.duration_s))
                                     .segment) + 1,
                         time_over_s=float(np.sum(over)) * dt_sample,
                         violated=bool(worst > limit * (1 + tolerance)))
        out.append(entry)
    return out


def _abs(pair):
    return pair[0], np.abs(pair[1])


def _moving(tg, rate, t, speed, threshold, window_s):
    """Slopes whose whole window (its centre and both ends) is in motion."""
    if not len(tg):
        return tg, rate
    keep = np.ones(len(tg), bool)
    for shift in (-window_s / 2, 0.0, window_s / 2):
        keep &= np.interp(tg + shift, t, speed) >= threshold
    return tg[keep], rate[keep]


def link(fd: FlightData) -> dict:
    """Setpoint stream, telemetry rates and gaps, loss from sequence numbers; the rates
    the bridge asked the vehicle for (``stream_rates_asked``, ``bridge.stream_rates``), if
    it did."""
    out: dict = {}
    sp = in_plan(fd, fd.setpoints) if fd.plan_window else fd.setpoints
    if sp is not None and len(sp) > 2:
        d = np.diff(sp.t_s)
        dw = np.diff(sp["wall_s"])
        span = sp.t_s[-1] - sp.t_s[0]
        nominal = fd.execution.rate_hz if fd.execution and fd.execution.rate_hz else None
        out["setpoints"] = {
            "count": int(len(sp)), "rate_hz": float((len(sp) - 1) / span) if span > 0
            else math.nan, "nominal_hz": nominal,
            "jitter_ms": float(np.std(d) * 1e3), "max_gap_s": float(np.max(d)),
            "wall_jitter_ms": float(np.std(dw) * 1e3), "wall_max_gap_s": float(np.max(dw)),
        }
    rates = {}
    parts = []   # (topic, indices of the vehicle's messages)
    for name, topic in fd.log.topics.items():
        if not name.startswith("/mavlink/in/") or not len(topic) or topic.sources is None:
            continue
        mine = np.flatnonzero(topic.sources.source_is(fd.log.vehicle))
        if not len(mine):
            continue
        pub = topic.publish_ns[mine].astype(float) * 1e-9
        wall = topic.log_ns[mine].astype(float) * 1e-9
        span = float(pub[-1] - pub[0]) if len(pub) > 1 else 0.0
        rates[name.rsplit("/", 1)[1]] = {
            "count": len(mine), "rate_hz": (len(mine) - 1) / span if span > 0 else math.nan,
            "max_gap_s": float(np.max(np.diff(pub))) if len(pub) > 1 else math.nan,
            "max_gap_wall_s": float(np.max(np.diff(wall))) if len(wall) > 1 else math.nan}
        parts.append((topic, _compact(topic.sequence[mine]), topic.sources.seq[mine]))
    out["telemetry"] = dict(sorted(rates.items()))
    asked = fd.log.topic("/bridge/stream_rates")   # only where the bridge asked for rates
    if asked is not None:
        doc = asked.decoded()[-1]
        out["stream_rates_asked"] = {"asked_hz": doc.get("asked_hz"),
                                     "results": doc.get("results")}
    received = sum(len(p[1]) for p in parts)
    seqs = _receipt_order_seqs(parts, fd.log.vehicle)
    if len(seqs) > 1:
        received, lost = packet_loss(seqs)
        out["loss"] = {"received": received, "lost": lost,
                       "fraction": lost / (lost + received) if lost + received else None}
    else:
        out["loss"] = {"received": received, "lost": None, "fraction": None,
                       "note": "no sequence numbers in this log (written before they were)"}
    return out


def _compact(a: np.ndarray) -> np.ndarray:
    """Record sequences as uint32 when they fit (MCAP's are): half the memory."""
    return a.astype(np.uint32) if len(a) and 0 <= a.min() and a.max() < 2**32 else a


def _receipt_order_seqs(parts, vehicle) -> np.ndarray:
    """The MAVLink sequence numbers of the vehicle's messages (``parts``: topic, their
    record sequences, their MAVLink sequence numbers), in receipt order (the bridge's
    record sequence, then the log time; a stable sort), those without one left out."""
    if not parts:
        return np.zeros(0, np.int16)
    sequence = np.concatenate([p[1] for p in parts])
    order = np.argsort(sequence, kind="stable")
    ordered = sequence[order]
    if len(ordered) > 1 and np.any(ordered[1:] == ordered[:-1]):   # ties: by log time
        log_ns = np.concatenate([t.log_ns[t.sources.source_is(vehicle)] for t, _, _ in parts])
        order = np.argsort(log_ns, kind="stable")
        order = order[np.argsort(sequence[order], kind="stable")]
    del ordered, sequence
    seqs = np.concatenate([p[2] for p in parts])[order]
    return seqs[seqs != NONE]


def packet_loss(seqs) -> tuple[int, int]:
    """(received, lost) from 8-bit sequence numbers in receipt order.

    Each number is unwrapped onto one increasing count (the nearest value to the last
    one, within ±128); lost = the span of the count minus the distinct values seen, so a
    late datagram counts as received, not as a loss after a jump back.
    """
    s = np.asarray(seqs, np.int64 if len(seqs) > 1 << 24 else np.int32)   # no overflow
    ext = np.empty(len(s), s.dtype)
    ext[0] = s[0]
    delta = np.diff(s)
    delta %= 256
    delta[delta >= 128] -= 256
    np.cumsum(delta, out=ext[1:])
    del delta
    ext[1:] += s[0]
    lo, hi = int(ext.min()), int(ext.max())
    ext -= lo
    seen = np.zeros(hi - lo + 1, bool)   # the distinct values, as a bitmap of the span
    seen[ext] = True
    return len(s), max(0, (hi - lo + 1) - int(np.count_nonzero(seen)))


def recovered_fraction(fd: FlightData) -> float | None:
    """Share of the planned flight time the recovered messages cover (1.0: complete);
    for a cut log without a plan (a ULog, a tlog), the share of the file that was read."""
    if fd.log.complete:
        return 1.0
    if fd.trajectory is None:
        return fd.log.bytes_read / fd.log.bytes_total if fd.log.bytes_total else None
    if fd.execution is None:
        return 0.0
    t0, t1 = fd.plan_window
    last = -math.inf
    for series in (fd.truth, fd.estimate, fd.setpoints):
        if series is not None and len(series):
            last = max(last, float(series.t_s[-1]))
    if not math.isfinite(last):
        return 0.0
    return float(min(1.0, max(0.0, (min(last, t1) - t0) / (t1 - t0))))


def estimates_apart_m(a: FlightData, b: FlightData, window: tuple[float, float]
                      ) -> float | None:
    """The median distance (m) between two logs' estimates over ``window`` (vehicle
    clock), ``b``'s interpolated at ``a``'s samples; None without samples of both."""
    if a.estimate is None or b.estimate is None or len(b.estimate) < 2:
        return None
    ea = a.estimate.window(*window)
    tb = b.estimate.t_s
    keep = (ea.t_s >= tb[0]) & (ea.t_s <= tb[-1])
    if not keep.any():
        return None
    t = ea.t_s[keep]
    pb = np.column_stack([np.interp(t, tb, b.estimate["pos"][:, k]) for k in range(3)])
    d = np.linalg.norm(ea["pos"][keep] - pb, axis=1)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if len(d) else None


def time_span_s(fd: FlightData) -> tuple[float, float]:
    """(first, last) vehicle-clock time (s) of the telemetry; (inf, -inf) if none."""
    lo, hi = math.inf, -math.inf
    for series in (fd.truth, fd.estimate, fd.attitude, fd.sigma):
        if series is not None and len(series):
            lo, hi = min(lo, float(series.t_s[0])), max(hi, float(series.t_s[-1]))
    return lo, hi


def duration_end_s(fd: FlightData) -> float:
    """The vehicle-clock end of the telemetry (of the mode timeline if it has none)."""
    hi = time_span_s(fd)[1]
    if not math.isfinite(hi):
        hi = fd.modes[-1].t_s if fd.modes else 0.0
    return hi


def duration_s(fd: FlightData) -> float:
    """Vehicle-clock span the telemetry covers."""
    lo, hi = time_span_s(fd)
    return hi - lo if hi > lo else 0.0


def flown_time_s(fd: FlightData) -> float | None:
    """Plan time of the last setpoint of the plan (the plan's end, if it was flown)."""
    sp = in_plan(fd, fd.setpoints)
    if sp is None:
        return None
    return float(sp.t_s[-1] - fd.execution.t0_vehicle_s)


def _reported_waypoint_span_s(fd: FlightData) -> float | None:
    """Vehicle seconds from the first MISSION_ITEM_REACHED to that of the mission's last
    NAV_WAYPOINT (its items' commands as the log saw them), or None."""
    waypoints = [seq for seq, cmd in fd.item_commands.items() if cmd == NAV_WAYPOINT]
    if not fd.items_reached or not waypoints:
        return None
    last = max(waypoints)
    at = [t for t, seq in fd.items_reached if seq == last]
    return at[0] - fd.items_reached[0][0] if at else None


def mission(fd: FlightData, segment_rows: list[dict]) -> dict:
    """The ground-station mission of a ``--vehicle-mission`` (or ``.plan``) flight: each
    waypoint with the flown arrival (plan time, s) and miss distance (m) of its segment
    end (``segment_rows``: what ``segments(fd)`` gave), the vehicle's own
    MISSION_ITEM_REACHED reports, and the flown path's smallest margin to the fence
    (``planner.fence``: positive inside), beside the plan's. {} when the log has no
    mission."""
    from planner.fence import Fence

    doc = fd.vehicle_mission
    if doc is None and not fd.items_reached:
        return {}
    out: dict = {"items_reached": [{"t_s": t, "seq": q} for t, q in fd.items_reached],
                 "last_waypoint_s": None, "last_waypoint_from": None}
    span = _reported_waypoint_span_s(fd)
    if span is not None:
        out.update(last_waypoint_s=span, last_waypoint_from="MISSION_ITEM_REACHED: from "
                   "the first item reached (the takeoff) to the last waypoint")
    if doc is None:
        return out
    ends = {s["end"]: s for s in segment_rows}
    wps = []
    for w in doc.get("waypoints", []):
        s = ends.get(w.get("name"), {})
        wps.append({"name": w.get("name"), "seq": w.get("seq"),
                    "pos_ned_m": [w.get("n_m"), w.get("e_m"), w.get("d_m")],
                    "arrival_s": s.get("arrival_s"), "miss_m": s.get("miss_m"),
                    "reached": s.get("reached")})
    out.update(source=doc.get("source"), end=doc.get("end"), items=len(doc.get("items", [])),
               skipped=doc.get("skipped", []), mission_id=doc.get("mission_id"),
               waypoints=wps, plan_fence_check=doc.get("fence_check"))
    if out["last_waypoint_s"] is None and wps and wps[-1]["reached"]:
        out.update(last_waypoint_s=wps[-1]["arrival_s"], last_waypoint_from="the plan: "
                   "from its start (the hover at the takeoff altitude) to the arrival at "
                   "the last waypoint")
    try:
        fence = Fence.from_dict(doc.get("fence") or {})
    except (KeyError, TypeError, ValueError):
        fence = Fence()
    track = fd.truth if fd.truth is not None else fd.estimate
    if not fence.empty and track is not None and len(track):
        pos = track["pos"]
        margins = [fence.margin_m(float(p[0]), float(p[1]), -float(p[2])) for p in pos]
        i = int(np.argmin([m for m, _ in margins]))
        t0 = fd.execution.t0_vehicle_s if fd.execution else 0.0
        out["fence"] = {"min_margin_m": margins[i][0], "boundary": margins[i][1],
                        "at_s": float(track.t_s[i] - t0), "breached": margins[i][0] < 0,
                        "source": "truth" if fd.truth is not None else "estimate"}
    return out


def replanning(fd: FlightData) -> dict:
    """The replans of a flight replanned in flight (``/plan/replans``): how many, how
    many kept the plan being flown and why, the latency (vehicle ms) p50 / p95."""
    if not fd.replans:
        return {}
    lat = np.array([_num(r, "latency_s") for r in fd.replans], float)
    lat = lat[np.isfinite(lat)] * 1e3
    failed = [r for r in fd.replans if not r.get("accepted")]
    reasons: dict[str, int] = {}
    for r in failed:
        why = str(r.get("reason") or r.get("status"))
        why = why.split(":")[0] if why.startswith("IPOPT") else why.split(" (")[0]
        reasons[why] = reasons.get(why, 0) + 1
    return {"replans": len(fd.replans), "accepted": len(fd.replans) - len(failed),
            "failures": len(failed), "failure_reasons": reasons,
            "latency_p50_ms": float(np.percentile(lat, 50)) if len(lat) else None,
            "latency_p95_ms": float(np.percentile(lat, 95)) if len(lat) else None,
            "latency_max_ms": float(np.max(lat)) if len(lat) else None,
            "versions": len(fd.versions)}


def _num(r: dict, key: str) -> float:
    v = r.get(key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan
