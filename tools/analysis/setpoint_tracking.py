"""Tracking against the vehicle's own setpoints: what a log without a plan supports (a
PX4 ULog, a tlog), and for our MCAP the same figure beside the plan tracking.

Position: the position setpoints (``FlightData.position_targets``: PX4's
``trajectory_setpoint``, or the SET_POSITION_TARGET_LOCAL_NED stream sent to the vehicle,
or the vehicle's POSITION_TARGET_LOCAL_NED reports) interpolated linearly at each sample of
the flown position (the truth where the log has one, and the estimate), per axis (N, E,
D), horizontal and vertical: RMS, max and when (vehicle clock, s). Counted only while the
vehicle is armed in a position-controlled mode (``flight_modes``: which modes count) and
where the setpoints bracket the sample no more than ``MAX_SETPOINT_GAP_S`` apart (the
stream is live); an axis the setpoint leaves unset (NaN) is not counted.

Attitude: the attitude setpoints (``vehicle_attitude_setpoint``, ATTITUDE_TARGET)
against the attitude estimate, roll, pitch and yaw (wrapped), while armed in any mode.
"""

from __future__ import annotations

import math

import numpy as np

from tools.analysis import flight_modes
from tools.analysis.flight_data import FlightData, Series
from tools.analysis.metrics import _error_block, _max_at, _rms, duration_end_s, unwrap, wrap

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


def _in_windows(t: np.ndarray, spans: list[tuple[float, float]]) -> np.ndarray:
    """Samples in [from, to) of a span: a state holds from its change to the next one."""
    keep = np.zeros(len(t), bool)
    for a, b in spans:
        keep |= (t >= a) & (t < b)
    return keep


def _spans(fd: FlightData, position_only: bool) -> tuple[list[tuple[float, float]], str]:
    end = duration_end_s(fd)
    if not fd.modes:
        return [(-math.inf, math.inf)], "no mode timeline in the log: every sample counted"
    counted = sorted({c.mode for c in fd.modes if c.armed and
                      (c.position_controlled or not position_only)})
    what = ("armed in a position-controlled mode" if position_only else "armed")
    spans = flight_modes.windows(fd.modes, end, position_only)
    if position_only and fd.landed:
        spans = flight_modes.intersect(spans, flight_modes.airborne(fd.landed, end))
        what += ", in the air"
    return spans, f"{what}: {', '.join(counted) if counted else 'none in this log'}"


def setpoint_tracking(fd: FlightData) -> dict:
    """Position and attitude against the setpoints; {} when the log has neither."""
    out: dict = {}
    sp = fd.position_targets
    if sp is not None and len(sp) >= 2:
        spans, counted = _spans(fd, position_only=True)
        block: dict = {"reference": fd.sources.get("position_setpoints"),
                       "counted": counted, "time": "vehicle clock (s)",
                       "interpolation": "linear between setpoints, none across gaps > "
                                        f"{MAX_SETPOINT_GAP_S:g} s"}
        for name, series in (("truth", fd.truth), ("estimate", fd.estimate)):
            if series is None or not len(series):
                continue
            keep = _in_windows(series.t_s, spans)
            t = series.t_s[keep]
            ref = interpolate(sp, "pos", t)
            err = series["pos"][keep] - ref
            live = np.isfinite(err).any(axis=1)
            if not live.any():
                continue
            entry = _error_block(err[live], t[live])
            entry["source"] = fd.sources.get(name, name)
            entry["counted_s"] = _covered_s(t[live])
            block[name] = entry
        if "truth" in block or "estimate" in block:
            out["position"] = block
    at = fd.attitude_targets
    if at is not None and len(at) >= 2 and fd.attitude is not None and len(fd.attitude):
        spans, counted = _spans(fd, position_only=False)
        keep = _in_windows(fd.attitude.t_s, spans)
        t = fd.attitude.t_s[keep]
        ref = np.column_stack([interpolate(_unwrapped(at, k), "a", t) for k in range(3)])
        err = np.degrees(np.abs(wrap(fd.attitude["att"][keep] - ref)))
        live = np.isfinite(err).any(axis=1)
        if live.any():
            block = {"reference": fd.sources.get("attitude_setpoints"),
                     "source": fd.sources.get("attitude"), "counted": counted,
                     "samples": int(live.sum()), "counted_s": _covered_s(t[live])}
            for k, axis in enumerate(("roll", "pitch", "yaw")):
                mx, when = _max_at(err[live, k], t[live])
                block[axis] = {"rms_deg": _rms(err[live, k]), "max_deg": mx,
                               "max_at_s": when}
            out["attitude"] = block
    return out


def _unwrapped(at: Series, k: int) -> Series:
    return Series(at.t_s, {"a": unwrap(at["att"][:, k])})


def _covered_s(t: np.ndarray) -> float:
    """Time the samples cover: the sum of their intervals, gaps over 1 s left out."""
    if len(t) < 2:
        return 0.0
    d = np.diff(t)
    return float(np.sum(d[d <= 1.0]))
