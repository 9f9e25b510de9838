"""PNG figures of a flown log, in the spirit of the paper's Figures 3-12.

``write_flight_plots(data, out_dir)`` writes what the log allows (reference dashed, flown
solid, estimate thin; times are plan time, s). The reference is the plan's or, for a
flight replanned in flight, the setpoints it was sent (``flown_reference``):

* ``path.png``: the horizontal path, east across and north up (Figs. 3, 8);
* ``position.png``: north, east, altitude against time beside their errors (Figs. 9-10);
* ``heading.png``: heading ψ against time and its error (Fig. 11);
* ``attitude.png``: pitch and roll, truth and estimate (Fig. 12);
* ``controls.png``: the plan's inputs ψ̇ and V̇ (θ̇ in 3D) against the flown ones
  (mean slopes over 1 s), and the collective thrust per unit mass u/m from SIM_STATE's
  specific force (Eq. 2);
* ``estimation.png``: estimate minus truth per axis with the EKF's ±2σ band;
* ``link.png``: setpoint intervals on the vehicle clock, with the mode changes;
* ``setpoints.png`` (a log without a plan: a PX4 ULog, a tlog): north, east, altitude
  against the vehicle's own position setpoints, beside the errors, the spans where the
  tracking is counted (armed, position-controlled) shaded; the path plot then shows the
  setpoints as its reference, and the attitude plot the attitude setpoints.

``write_comparison_plots(datas, labels, out_dir)``: the paths and the tracking errors of
several logs on common axes (``compare_path.png``, ``compare_tracking.png``: against the
reference flown, the truth's or else the estimate's), and ``compare_setpoints.png``: each
log's estimate against its own setpoints in OFFBOARD on the vehicle clock (our MCAP and
PX4's ULog of one flight on one time axis). Agg canvas only: no display, no pyplot state.

A time series longer than the figure has pixels is drawn thinned to them (``thin``: per
pixel column the smallest and the largest sample), so an hour's flight costs what a
minute's does and no peak is lost at the figure's size.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from tools.analysis import flight_modes
from tools.analysis.flight_data import FlightData
from tools.analysis.heap import give_back
from tools.analysis.metrics import (
    _slope,
    duration_end_s,
    flown_reference,
    in_plan,
    replanned,
    truth_resolution_std_m,
    unwrap,
    wrap,
)
from tools.analysis.setpoint_tracking import interpolate

DPI = 100
REF = {"color": "k", "linestyle": "--", "linewidth": 1.0, "label": "reference"}
SETPOINT = {**REF, "label": "setpoint"}
TRUTH = {"color": "tab:blue", "linewidth": 1.3, "label": "flown (truth)"}
EST = {"color": "tab:orange", "linewidth": 0.8, "label": "estimate"}
#: the samples a time series keeps: the smallest and the largest of each pixel column
#: of the widest figure (11 in at ``DPI``)
MAX_POINTS = 2 * 11 * DPI


def thin(x, y, max_points: int = MAX_POINTS):
    """``(x, y)`` [N] as at most about ``max_points`` samples, in order: of each of
    ``max_points / 2`` runs of consecutive samples the smallest and the largest ``y`` (a
    run of NaN keeps one, so a gap stays a gap). Shorter series come back as they are."""
    x, y = np.asarray(x), np.asarray(y)
    n = len(y)
    if n <= max_points:
        return x, y
    run = -(-n // (max_points // 2))
    runs = -(-n // run)
    padded = np.concatenate([y.astype(float), np.full(runs * run - n, np.nan)])
    padded = padded.reshape(runs, run)
    nan = np.isnan(padded)
    base = np.arange(runs) * run
    keep = np.concatenate([base + np.where(nan, np.inf, padded).argmin(axis=1),
                           base + np.where(nan, -np.inf, padded).argmax(axis=1)])
    keep = np.unique(keep[keep < n])
    return x[keep], y[keep]


def _line(ax, x, y, *fmt, **style):
    """``ax.plot`` of a time series, thinned to the figure's pixels (``thin``)."""
    return ax.plot(*thin(x, y), *fmt, **style)


def _style_row(ax, ylabel: str, legend: bool) -> None:
    """One row of a stacked figure: its label, the grid, the legend on the first row."""
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(fontsize=8)


def _ref_style(fd: FlightData) -> dict:
    """The reference's line: the plan, or the setpoints of a flight replanned in flight."""
    return {**REF, "label": "reference (setpoints, replanned)"} if replanned(fd) else REF


def _save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` and let go of its artists now: a figure of a long flight holds its
    lines' data, and its reference cycles would keep them until a collection; the
    next figure then grows into the pages this one had (``heap.give_back``)."""
    FigureCanvasAgg(fig)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    fig.clear()
    give_back()
    return path


def _time_label(fd: FlightData) -> str:
    """The x axis: plan time when the plan's start is known, else the vehicle clock (a
    ULog: time since the log's start)."""
    if fd.plan_window:
        return "plan time (s)"
    return "time since the log's start (s)" if fd.log.format == "ulog" else \
        "vehicle time (s)"


def _ref_grid(fd: FlightData, n: int = 2000):
    """Plan time [n] (s), heading [n] (rad) and position [n, 3] of the reference flown
    (``flown_reference``) over the plan window."""
    t0, t1 = fd.plan_window
    t = np.linspace(t0, t1, n)
    pos, yaw = flown_reference(fd, t)
    return t - t0, yaw, pos


def write_flight_plots(fd: FlightData, out_dir) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    have_ref = fd.trajectory is not None and fd.execution is not None
    truth, est = in_plan(fd, fd.truth), in_plan(fd, fd.estimate)
    if not have_ref:  # no plan window: the whole flight, on the vehicle clock
        truth, est = fd.truth, fd.estimate
    t_of = fd.plan_t if have_ref else (lambda t: t)
    if have_ref or truth is not None or est is not None:
        written.append(_path(fd, truth, est, have_ref, out / "path.png"))
    if have_ref and (truth is not None or est is not None):
        written.append(_position(fd, truth, est, out / "position.png"))
        if truth is not None:
            written.append(_heading(fd, truth, out / "heading.png"))
            written.append(_controls(fd, truth, out / "controls.png"))
    if truth is not None or fd.attitude is not None:
        written.append(_attitude(fd, truth, t_of, out / "attitude.png"))
    if fd.truth is not None and fd.estimate is not None:
        written.append(_estimation(fd, t_of, out / "estimation.png"))
    if fd.setpoints is not None and len(fd.setpoints) > 2:
        written.append(_link(fd, t_of, out / "link.png"))
    if not have_ref and fd.position_targets is not None and len(fd.position_targets) > 1 \
            and (truth is not None or est is not None):
        written.append(_setpoint_position(fd, truth, est, out / "setpoints.png"))
    return written


def _path(fd, truth, est, have_ref, path: Path) -> Path:
    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot()
    if have_ref:
        _, _, pos = _ref_grid(fd)
        ax.plot(pos[:, 1], pos[:, 0], **_ref_style(fd))
        for k, v in enumerate(fd.versions):  # the plans spliced in by replans in flight
            nodes = np.asarray(v.get("path_ned_m") or [], float).reshape(-1, 3)
            ax.plot(nodes[:, 1], nodes[:, 0], color="tab:purple", linewidth=0.5, alpha=0.35,
                    label="replans" if k == 0 else None)
        off = fd.execution.offset_ne_m
        for seg in fd.trajectory.segments:
            x, y = seg.states[-1][0] + off[0], seg.states[-1][1] + off[1]
            ax.plot(y, x, "o", color="tab:red", ms=4)
            ax.annotate(seg.end, (y, x), textcoords="offset points", xytext=(4, 4), fontsize=8)
        first = fd.trajectory.segments[0]
        ax.annotate(first.start, (first.states[0][1] + off[1], first.states[0][0] + off[0]),
                    textcoords="offset points", xytext=(4, 4), fontsize=8)
    elif fd.position_targets is not None and len(fd.position_targets):
        sp = fd.position_targets["pos"]
        ax.plot(sp[:, 1], sp[:, 0], **SETPOINT)
    if truth is not None:
        ax.plot(truth["pos"][:, 1], truth["pos"][:, 0], **TRUTH)
    if est is not None:
        ax.plot(est["pos"][:, 1], est["pos"][:, 0], **EST)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("path (map view)")
    return _save(fig, path)


def _position(fd, truth, est, path: Path) -> Path:
    fig = Figure(figsize=(11, 8))
    names = ("north (m)", "east (m)", "altitude (m)")
    sign = (1.0, 1.0, -1.0)
    tr, _, pos = _ref_grid(fd)
    for i in range(3):
        ax = fig.add_subplot(3, 2, 2 * i + 1)
        ax.plot(tr, sign[i] * pos[:, i], **_ref_style(fd))
        err_ax = fig.add_subplot(3, 2, 2 * i + 2)
        for series, style in ((truth, TRUTH), (est, EST)):
            if series is None:
                continue
            t = fd.plan_t(series.t_s)
            _line(ax, t, sign[i] * series["pos"][:, i], **style)
            ref_pos, _ = flown_reference(fd, series.t_s)
            _line(err_ax, t, sign[i] * (series["pos"][:, i] - ref_pos[:, i]) * 100.0,
                  **{**style, "label": f"{style['label']} - reference"})
        ax.set_ylabel(names[i])
        err_ax.set_ylabel("error (cm)")
        for a in (ax, err_ax):
            a.grid(True, alpha=0.3)
        if i == 0:
            ax.legend(fontsize=8)
            err_ax.legend(fontsize=8)
        if i == 2:
            ax.set_xlabel("plan time (s)")
            err_ax.set_xlabel("plan time (s)")
    return _save(fig, path)


def _setpoint_position(fd, truth, est, path: Path) -> Path:
    fig = Figure(figsize=(11, 8))
    names = ("north (m)", "east (m)", "altitude (m)")
    sign = (1.0, 1.0, -1.0)
    sp = fd.position_targets
    spans = flight_modes.windows(fd.modes, duration_end_s(fd)) if fd.modes else []
    if spans and fd.landed:
        spans = flight_modes.intersect(spans, flight_modes.airborne(fd.landed,
                                                                    duration_end_s(fd)))
    for i in range(3):
        ax = fig.add_subplot(3, 2, 2 * i + 1)
        err_ax = fig.add_subplot(3, 2, 2 * i + 2)
        _line(ax, sp.t_s, sign[i] * sp["pos"][:, i], **SETPOINT)
        for series, style in ((truth, TRUTH), (est, EST)):
            if series is None:
                continue
            _line(ax, series.t_s, sign[i] * series["pos"][:, i], **style)
            ref = interpolate(sp, "pos", series.t_s)
            _line(err_ax, series.t_s, sign[i] * (series["pos"][:, i] - ref[:, i]) * 100.0,
                  **{**style, "label": f"{style['label']} - setpoint"})
        for a in (ax, err_ax):
            for lo, hi in spans:
                a.axvspan(lo, hi, color="tab:green", alpha=0.08, linewidth=0)
            a.grid(True, alpha=0.3)
        ax.set_ylabel(names[i])
        err_ax.set_ylabel("error (cm)")
        if i == 0:
            ax.legend(fontsize=8)
            err_ax.legend(fontsize=8, title="shaded: counted", title_fontsize=7)
        if i == 2:
            ax.set_xlabel(_time_label(fd))
            err_ax.set_xlabel(_time_label(fd))
    return _save(fig, path)


def _heading(fd, truth, path: Path) -> Path:
    fig = Figure(figsize=(10, 6))
    ax, ax2 = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    tr, ref_yaw, _ = _ref_grid(fd)
    ax.plot(tr, np.degrees(ref_yaw), **_ref_style(fd))
    t = fd.plan_t(truth.t_s)
    _, ref_yaw = flown_reference(fd, truth.t_s)
    yaw = ref_yaw + wrap(truth["att"][:, 2] - ref_yaw)  # unwrapped onto the reference's
    _line(ax, t, np.degrees(yaw), **TRUTH)
    _line(ax2, t, np.degrees(wrap(truth["att"][:, 2] - ref_yaw)), **TRUTH)
    ax.set_ylabel("heading ψ (deg)")
    ax2.set_ylabel("heading error (deg)")
    ax2.set_xlabel("plan time (s)")
    for a in (ax, ax2):
        a.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _attitude(fd, truth, t_of, path: Path) -> Path:
    fig = Figure(figsize=(10, 6))
    for i, (k, name) in enumerate(((1, "pitch θ (deg)"), (0, "roll φ (deg)"))):
        ax = fig.add_subplot(2, 1, i + 1)
        if truth is not None:
            _line(ax, t_of(truth.t_s), np.degrees(truth["att"][:, k]), **TRUTH)
        if fd.attitude is not None:
            att = fd.attitude
            if fd.plan_window:
                att = att.window(*fd.plan_window)
            _line(ax, t_of(att.t_s), np.degrees(att["att"][:, k]), **EST)
        if fd.attitude_targets is not None and len(fd.attitude_targets):
            at = fd.attitude_targets
            if fd.plan_window:
                at = at.window(*fd.plan_window)
            _line(ax, t_of(at.t_s), np.degrees(at["att"][:, k]), **SETPOINT)
        _style_row(ax, name, legend=i == 0)
    ax.set_xlabel(_time_label(fd))
    return _save(fig, path)


def _controls(fd, truth, path: Path) -> Path:
    dim3 = not fd.plan_is_2d
    rows = 4 if dim3 else 3
    fig = Figure(figsize=(10, 2.4 * rows))
    t0, t1 = fd.plan_window
    tv = np.linspace(t0, t1, 2000)
    s, _ = fd.reference(tv)  # the plan's inputs (only the first plan's, replanned)
    tr = tv - t0
    t, v = truth.t_s, truth["vel"]
    speed = np.linalg.norm(v, axis=1)
    panels = [("ψ̇ (deg/s)", s.yaw_rate_rad_s, unwrap(truth["att"][:, 2]), True),
              ("V̇ (m/s²)", s.accel_m_s2, speed, False)]
    if dim3:
        gamma = np.arctan2(-v[:, 2], np.hypot(v[:, 0], v[:, 1]))
        panels.append(("θ̇ (deg/s)", s.pitch_rate_rad_s, gamma, True))
    lim = fd.limits
    bounds = {"ψ̇ (deg/s)": lim.get("heading_rate_max_deg_s"),
              "V̇ (m/s²)": lim.get("accel_max_m_s2"),
              "θ̇ (deg/s)": lim.get("pitch_rate_max_deg_s")}
    for i, (name, ref, flown, deg) in enumerate(panels):
        ax = fig.add_subplot(rows, 1, i + 1)
        k = np.degrees if deg else (lambda x: x)
        ax.step(tr, k(ref), where="post",
                **({**REF, "label": "first plan"} if fd.versions else REF))
        tg, d = _slope(t, flown, 1.0)
        if len(tg):
            _line(ax, fd.plan_t(tg), k(d), **{**TRUTH, "label": "flown (1 s mean slope)"})
        b = bounds.get(name)
        if b:
            for sgn in (1, -1):
                ax.axhline(sgn * b, color="tab:red", linewidth=0.8, linestyle=":")
        _style_row(ax, name, legend=i == 0)
    ax = fig.add_subplot(rows, 1, rows)
    _line(ax, fd.plan_t(t), -truth["specific_force"][:, 2], **{**TRUTH, "label": "u/m"})
    ax.axhline(9.80665, color="0.5", linewidth=0.8, linestyle=":", label="g")
    ax.set_ylabel("thrust u/m (m/s²)")
    ax.set_xlabel("plan time (s)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _estimation(fd, t_of, path: Path) -> Path:
    fig = Figure(figsize=(10, 7))
    est = fd.estimate.window(float(fd.truth.t_s[0]), float(fd.truth.t_s[-1]))
    if fd.plan_window:
        est = est.window(*fd.plan_window)
    t = est.t_s
    for i, name in enumerate(("north", "east", "down")):
        ax = fig.add_subplot(3, 1, i + 1)
        if len(t):
            truth = np.interp(t, fd.truth.t_s, fd.truth["pos"][:, i])
            _line(ax, t_of(t), (est["pos"][:, i] - truth) * 100.0,
                  **{**EST, "linewidth": 0.5, "alpha": 0.7, "label": "estimate - truth"})
            if fd.sigma is not None and len(fd.sigma) > 1:
                s = np.interp(t, fd.sigma.t_s, fd.sigma["pos"][:, i]) * 100.0
                floor = truth_resolution_std_m(fd)[i] * 100.0
                if floor:
                    tb, sb = thin(t_of(t), np.sqrt(s * s + floor * floor))
                    ax.fill_between(tb, -2 * sb, 2 * sb, color="tab:green",
                                    alpha=0.15, zorder=3,
                                    label="±2σ with the truth's 1e-7° rounding")
                tb, sb = thin(t_of(t), s)
                ax.fill_between(tb, -2 * sb, 2 * sb, color="tab:green", alpha=0.35,
                                zorder=3, label="EKF ±2σ")
        _style_row(ax, f"{name} (cm)", legend=i == 0)
    ax.set_xlabel(_time_label(fd))
    return _save(fig, path)


def _link(fd, t_of, path: Path) -> Path:
    fig = Figure(figsize=(10, 4))
    ax = fig.add_subplot()
    sp = fd.setpoints
    _line(ax, t_of(sp.t_s[1:]), np.diff(sp.t_s) * 1000.0, ".", ms=2, color="tab:blue",
          label="setpoint interval (vehicle ms)")
    top = max(1.0, float(np.percentile(np.diff(sp.t_s) * 1000.0, 99.9)) * 1.3)
    for t, kind, text in fd.events:
        if kind == "mode":
            ax.axvline(t_of(t), color="0.6", linewidth=0.6)
            ax.annotate(text.replace("vehicle: ", ""), (t_of(t), top * 0.95), rotation=90,
                        fontsize=7, va="top", ha="right")
    ax.set_ylim(0, top)
    ax.set_xlabel(_time_label(fd))
    ax.set_ylabel("interval (ms)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def write_comparison_plots(datas: list[FlightData], labels: list[str], out_dir) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot()
    fig2 = Figure(figsize=(10, 4))
    ax2 = fig2.add_subplot()
    fig3 = Figure(figsize=(10, 4))
    ax3 = fig3.add_subplot()
    drew_ref = False
    for fd, label in zip(datas, labels, strict=True):
        if fd.trajectory is not None and fd.execution is not None and not drew_ref:
            _, _, pos = _ref_grid(fd)
            ax.plot(pos[:, 1], pos[:, 0], **_ref_style(fd))
            drew_ref = True
        _setpoint_error(fd, label, ax3)
        # the truth against the reference flown, else the estimate (a PX4 flight)
        flown, what = in_plan(fd, fd.truth), "truth"
        if flown is None:
            flown, what = in_plan(fd, fd.estimate), "estimate"
        if flown is None:
            # no plan (a ULog, a tlog): its whole flown path, on the map only
            flown = fd.truth if fd.truth is not None else fd.estimate
            if fd.trajectory is None and flown is not None and len(flown):
                ax.plot(flown["pos"][:, 1], flown["pos"][:, 0], linewidth=1.2,
                        label=f"{label} ({'truth' if flown is fd.truth else 'estimate'})")
            continue
        ax.plot(flown["pos"][:, 1], flown["pos"][:, 0], linewidth=1.2,
                label=label if what == "truth" else f"{label} (estimate)")
        ref_pos, _ = flown_reference(fd, flown.t_s)
        err = np.hypot(*(flown["pos"][:, :2] - ref_pos[:, :2]).T) * 100.0
        _line(ax2, fd.plan_t(flown.t_s), err, linewidth=1.0,
              label=label if what == "truth" else f"{label} (estimate)")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax2.set_xlabel("plan time (s)")
    ax2.set_ylabel("horizontal tracking error (cm)")
    ax2.grid(True, alpha=0.3)
    ax3.set_xlabel("vehicle clock (s)")
    ax3.set_ylabel("estimate - setpoint, horizontal (cm)")
    ax3.set_title("against the setpoints, in OFFBOARD (armed, in the air)", fontsize=9)
    ax3.grid(True, alpha=0.3)
    for a in (ax, ax2, ax3):
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=8)
    return [_save(fig, out / "compare_path.png"), _save(fig2, out / "compare_tracking.png"),
            _save(fig3, out / "compare_setpoints.png")]


def _setpoint_error(fd: FlightData, label: str, ax) -> None:
    """The estimate's horizontal error against the log's own setpoints in OFFBOARD
    (armed, in the air), on the vehicle clock: what our MCAP and PX4's ULog of one flight
    both hold (``setpoint_tracking``'s ``offboard``)."""
    sp, est = fd.position_targets, fd.estimate
    if sp is None or len(sp) < 2 or est is None or not len(est) or not fd.modes:
        return
    end = duration_end_s(fd)
    spans = flight_modes.windows(fd.modes, end, modes=frozenset({flight_modes.OFFBOARD}))
    if fd.landed:
        spans = flight_modes.intersect(spans, flight_modes.airborne(fd.landed, end))
    keep = np.zeros(len(est), bool)
    for lo, hi in spans:
        keep |= (est.t_s >= lo) & (est.t_s < hi)
    if not keep.any():
        return
    t = est.t_s[keep]
    err = est["pos"][keep, :2] - interpolate(sp, "pos", t)[:, :2]
    _line(ax, t, np.hypot(err[:, 0], err[:, 1]) * 100.0, linewidth=0.8,
          label=f"{label} ({str(fd.sources.get('position_setpoints')).split(' (')[0]})")
