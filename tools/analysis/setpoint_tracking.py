"""Tracking against the vehicle's own setpoints: what a log without a plan supports (a
PX4 ULog, a tlog), and for our MCAP the same figure beside the plan tracking.

Position: the position setpoints (``FlightData.position_targets``: PX4's
``trajectory_setpoint``, or the SET_POSITION_TARGET_LOCAL_NED stream sent to the vehicle,
or the vehicle's POSITION_TARGET_LOCAL_NED reports) interpolated linearly at each sample of
the flown position (the truth where the log has one, and the estimate), per axis (N, E,
D), horizontal and vertical: RMS, max and when (vehicle clock, s). Counted only while the
vehicle is armed and in the air in a mode whose controller follows these setpoints
(``flight_modes``): setpoints *sent* to the vehicle are flown only in OFFBOARD (in HOLD or
LAND the vehicle makes its own, and the stream stops), the vehicle's own setpoints in
every position-controlled mode; and only where the setpoints bracket the sample no more
than ``MAX_SETPOINT_GAP_S`` apart (the stream is live); an axis the setpoint leaves unset
(NaN) is not counted.

``offboard``: the same restricted to OFFBOARD (armed, in the air), for every log that has
OFFBOARD time, and ``plan``: that within the plan window (our MCAP's; a ULog side by side
with our MCAP of the same flight is lent its window: ``summary.lend_plan_window``). In
OFFBOARD the vehicle flies a companion's setpoints, and our MCAP and PX4's ULog of one
flight see it on one clock (PX4's boot time): the side by side compares them there. PX4's
``trajectory_setpoint`` in OFFBOARD is the setpoints the companion sent as PX4 received
them (at the logger's rate, 5 Hz by default), so the two logs' figures agree to the
interpolation between PX4's samples and the edges of the window: our log sees a mode
change in the next 1 Hz heartbeat, or at the accepted COMMAND_ACK of the command that
asked for it (``flight_data``), and the lift-off in the next 5 Hz EXTENDED_SYS_STATE (up
to 0.2 s late, while the climb's first step to the start altitude is metres off).

Attitude: the attitude setpoints (``vehicle_attitude_setpoint``, ATTITUDE_TARGET)
against the attitude estimate, roll, pitch and yaw (wrapped), while armed in any mode.
"""

from __future__ import annotations

import math

import numpy as np

from tools.analysis import flight_modes
from tools.analysis.flight_data import (
    MAX_SETPOINT_GAP_S,
    SENT_SETPOINTS,
    FlightData,
    Series,
    interpolate,
)
from tools.analysis.metrics import _error_block, _max_at, _rms, duration_end_s, unwrap, wrap


def _in_windows(t: np.ndarray, spans: list[tuple[float, float]]) -> np.ndarray:
    """Samples in [from, to) of a span: a state holds from its change to the next one."""
    keep = np.zeros(len(t), bool)
    for a, b in spans:
        keep |= (t >= a) & (t < b)
    return keep


def _spans(fd: FlightData, position_only: bool, modes: frozenset[str] | None = None
           ) -> tuple[list[tuple[float, float]], str]:
    end = duration_end_s(fd)
    if not fd.modes:
        return [(-math.inf, math.inf)], "no mode timeline in the log: every sample counted"
    counted = sorted({c.mode for c in fd.modes if c.armed and
                      (c.position_controlled or not position_only) and
                      (modes is None or c.mode in modes)})
    what = ("armed" if not position_only else
            f"armed in {' or '.join(sorted(modes))}" if modes else
            "armed in a position-controlled mode")
    spans = flight_modes.windows(fd.modes, end, position_only, modes)
    if position_only and fd.landed:
        spans = flight_modes.intersect(spans, flight_modes.airborne(fd.landed, end))
        what += ", in the air"
    if modes:
        return spans, what if counted else f"{what}: never in this log"
    return spans, f"{what}: {', '.join(counted) if counted else 'none in this log'}"


#: counted for setpoints sent to the vehicle: the only mode in which it flies them
_OFFBOARD_ONLY = frozenset({flight_modes.OFFBOARD})


def _sent(fd: FlightData) -> bool:
    """The position setpoints are the stream sent to the vehicle (not its own)."""
    return str(fd.sources.get("position_setpoints", "")).startswith(SENT_SETPOINTS)


def _position_block(fd: FlightData, spans: list[tuple[float, float]], counted: str
                    ) -> dict | None:
    sp = fd.position_targets
    block: dict = {"reference": fd.sources.get("position_setpoints"),
                   "counted": counted, "time": "vehicle clock (s)",
                   "spans_s": [[a, b] for a, b in spans],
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
        entry["from_s"], entry["to_s"] = float(t[live][0]), float(t[live][-1])
        block[name] = entry
    return block if "truth" in block or "estimate" in block else None


def plan_block(fd: FlightData, window: tuple[float, float], label: str) -> dict | None:
    """The position block counted in OFFBOARD (armed, in the air) within ``window`` (the
    plan's, on the vehicle clock), or None."""
    if fd.position_targets is None or len(fd.position_targets) < 2:
        return None
    spans, counted = _spans(fd, True, _OFFBOARD_ONLY)
    spans = flight_modes.intersect(spans, [(float(window[0]), float(window[1]))])
    block = _position_block(fd, spans, f"{counted}, in {label}")
    if block is not None:
        block["window_s"] = [float(window[0]), float(window[1])]
    return block


def setpoint_tracking(fd: FlightData) -> dict:
    """Position (``position``; ``offboard`` and ``plan``, see the module docstring) and
    attitude against the setpoints; {} when the log has neither."""
    out: dict = {}
    sp = fd.position_targets
    if sp is not None and len(sp) >= 2:
        only = _OFFBOARD_ONLY if _sent(fd) else None
        block = _position_block(fd, *_spans(fd, True, only))
        if block:
            out["position"] = block
        if any(c.armed and c.mode == flight_modes.OFFBOARD for c in fd.modes):
            off = dict(block) if only and block else \
                _position_block(fd, *_spans(fd, True, _OFFBOARD_ONLY))
            if off:
                out["offboard"] = off
            if fd.plan_window is not None:
                plan = plan_block(fd, fd.plan_window, "the plan window")
                if plan:
                    out["plan"] = plan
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
