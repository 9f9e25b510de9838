"""The flight at a glance, as PX4's Flight Review shows it: log duration, flight time
(armed), distance, maximum speeds, maximum tilt, the vehicle and its software, the mode
timeline, failsafes and warnings. For every log kind (ULog, tlog, our MCAP), from the
estimate (``FlightData.estimate``), the attitude estimate and the mode timeline; the
``sources`` entry names the topics each figure came from.

- distance: the length of the estimated path over the whole log (consecutive finite
  samples), as Flight Review sums ``vehicle_local_position``;
- speeds: |v_h| = hypot(vn, ve), up = max(-vd), down = max(vd), |v| (m/s);
- tilt: the angle between the body z axis and the vertical, acos(cos φ cos θ) (deg);
- flight time: the time armed (``flight_modes.windows``), to the end of the log.
"""

from __future__ import annotations

import math

import numpy as np

from tools.analysis import flight_modes
from tools.analysis.flight_data import FlightData
from tools.analysis.metrics import duration_end_s, duration_s

WARNING_KINDS = ("warning", "error", "fatal")


def flight_summary(fd: FlightData) -> dict:
    end = duration_end_s(fd)
    log_duration = fd.info.get("log_duration_s")
    out: dict = {
        "vehicle": fd.info.get("vehicle"), "software": fd.info.get("software"),
        "airframe": fd.info.get("airframe"),
        "log_duration_s": float(log_duration) if log_duration else duration_s(fd),
        "flight_time_s": None, "distance_m": None, "max_speed_m_s": None,
        "max_speed_horizontal_m_s": None, "max_speed_up_m_s": None,
        "max_speed_down_m_s": None, "max_tilt_deg": None,
        "modes": flight_modes.timeline(fd.modes, end),
        "failsafes": [], "warnings": [],
        "sources": {k: fd.sources[k] for k in ("estimate", "attitude", "modes", "events",
                                                "failsafes") if k in fd.sources},
    }
    if fd.modes:
        out["flight_time_s"] = sum(b - a for a, b in
                                   flight_modes.windows(fd.modes, end, position_only=False))
    est = fd.estimate
    if est is not None and len(est) > 1:
        pos, vel = est["pos"], est["vel"]
        ok = np.isfinite(pos).all(axis=1)
        step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
        if ok.any():
            out["distance_m"] = float(np.sum(step[ok[1:] & ok[:-1]]))
        if np.isfinite(vel).any():
            h = np.hypot(vel[:, 0], vel[:, 1])
            out.update(max_speed_m_s=_max(np.linalg.norm(vel, axis=1)),
                       max_speed_horizontal_m_s=_max(h),
                       max_speed_up_m_s=_max(-vel[:, 2]), max_speed_down_m_s=_max(vel[:, 2]))
    if fd.attitude is not None and len(fd.attitude):
        att = fd.attitude["att"]
        with np.errstate(invalid="ignore"):
            tilt = np.degrees(np.arccos(np.clip(np.cos(att[:, 0]) * np.cos(att[:, 1]),
                                                -1.0, 1.0)))
        out["max_tilt_deg"] = _max(tilt)
    for t, kind, text in fd.events:
        row = {"t_s": t, "level": kind, "text": text}
        if kind == "failsafe" or "failsafe" in text.lower():
            out["failsafes"].append(row)
        elif kind in WARNING_KINDS:
            out["warnings"].append(row)
    return out


def _max(x: np.ndarray) -> float | None:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.max(x)) if len(x) else None


def text_lines(f: dict) -> list[str]:
    """The summary for the terminal (``mintime analyze``)."""
    def v(x, unit, digits=2):
        return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) \
            else f"{x:.{digits}f} {unit}"

    lines = ["  flight (as Flight Review shows it):"]
    for label, value in (("vehicle", f.get("vehicle")), ("software", f.get("software")),
                         ("airframe", f.get("airframe"))):
        if value:
            lines.append(f"    {label:24s} {value}")
    lines += [
        f"    {'log duration':24s} {v(f['log_duration_s'], 's', 1)}",
        f"    {'flight time (armed)':24s} {v(f['flight_time_s'], 's', 1)}",
        f"    {'distance':24s} {v(f['distance_m'], 'm', 1)}",
        f"    {'max speed (horizontal)':24s} {v(f['max_speed_horizontal_m_s'], 'm/s')}",
        f"    {'max speed up / down':24s} {v(f['max_speed_up_m_s'], 'm/s')} / "
        f"{v(f['max_speed_down_m_s'], 'm/s')}",
        f"    {'max tilt':24s} {v(f['max_tilt_deg'], 'deg', 1)}",
    ]
    if f["modes"]:
        lines.append("    modes: " + " -> ".join(
            f"{m['mode']}{'' if m['armed'] else ' (disarmed)'} {m['duration_s']:.1f} s"
            for m in f["modes"]))
    for key in ("failsafes", "warnings"):
        rows = f[key]
        if rows:
            shown = "; ".join(f"{r['t_s']:.1f} s {r['text'].replace('vehicle: ', '')}"
                              for r in rows[:6])
            more = f" (+{len(rows) - 6} more)" if len(rows) > 6 else ""
            lines.append(f"    {key} (vehicle s): {shown}{more}")
    return lines
