"""PNG figures of a planned mission, in the spirit of the paper's Figures 3-7.

``write_plan_plots(plan, out_dir)`` writes:

* ``path_2d.png``: the horizontal path, y east across and x north up (map view), with the
  configurations marked, named and given a heading arrow (Fig. 3).
* ``path_3d.png``, 3D missions only: the path in space with the configurations (Fig. 5).
* ``profiles.png``: the time profiles of heading ψ, speed V (and pitch θ in 3D) beside
  their piecewise-constant controls ψ̇, V̇ (and θ̇), bounds dashed and segment
  boundaries as thin vertical lines (Figs. 4, 6 and 7).

Figures are drawn on :class:`matplotlib.figure.Figure` with the Agg canvas, so no
pyplot state or display is involved.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

FIGSIZE = (10, 7)
DPI = 110
SAMPLES = 2000
BOUND_STYLE = {"color": "tab:red", "linestyle": "--", "linewidth": 1.0}
SEGMENT_STYLE = {"color": "0.75", "linewidth": 0.6, "zorder": 0}


def write_plan_plots(plan, out_dir) -> list[Path]:
    """Write the PNG figures of ``plan`` into ``out_dir`` (created if needed).

    Returns the written paths: path_2d.png, path_3d.png (3D missions only), profiles.png.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    traj = plan.trajectory
    sample = traj.sample(np.linspace(0.0, traj.duration_s, SAMPLES))
    figures = [("path_2d.png", _path_2d(plan, sample))]
    if plan.mission.dim == 3:
        figures.append(("path_3d.png", _path_3d(plan, sample)))
    figures.append(("profiles.png", _profiles(plan, sample)))
    written = []
    for name, fig in figures:
        path = out / name
        FigureCanvasAgg(fig)
        fig.savefig(path, dpi=DPI)
        fig.clear()
        written.append(path)
    return written


def _title(plan, what: str) -> str:
    mode = ", joint" if plan.joint else ""
    return (f"{plan.mission.name}: {what} ({plan.method}{mode}, "
            f"total {plan.total_time_s:.1f} s)")


def _grouped(configs, keys) -> list[tuple[tuple[float, ...], str, list]]:
    """Configurations sharing a position (rounded to 1 cm) as one point with a joint label."""
    groups: dict[tuple[float, ...], list] = {}
    for c in configs:
        groups.setdefault(tuple(round(getattr(c, k), 2) for k in keys), []).append(c)
    return [(pos, ", ".join(c.name for c in cs), cs) for pos, cs in groups.items()]


def _path_2d(plan, sample) -> Figure:
    """Map view of the path: y east horizontal, x north vertical (Fig. 3)."""
    fig = Figure(figsize=FIGSIZE)
    ax = fig.add_subplot()
    pos = sample.pos_m
    ax.plot(pos[:, 1], pos[:, 0], color="tab:blue", linewidth=1.5, label="planned path")
    configs = plan.mission.configurations
    span = max(np.ptp(pos[:, 0]), np.ptp(pos[:, 1]), 1.0)
    arrow = 0.05 * span
    for (x, y), label, cs in _grouped(configs, ("x_m", "y_m")):
        ax.plot(y, x, "o", color="tab:orange", markersize=6, zorder=3)
        for c in cs:
            ax.annotate("", xy=(y + arrow * math.sin(c.heading_rad),
                                x + arrow * math.cos(c.heading_rad)), xytext=(y, x),
                        arrowprops={"arrowstyle": "->", "color": "tab:green", "lw": 1.2})
        ax.annotate(label, (y, x), xytext=(6, 6), textcoords="offset points", fontsize=9,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none",
                          "alpha": 0.7})
    ax.plot([], [], "o", color="tab:orange", label="configurations")
    ax.plot([], [], color="tab:green", label="heading at configuration")
    ax.set_xlabel("y east [m]")
    ax.set_ylabel("x north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.08)
    ax.grid(True, linewidth=0.4, alpha=0.5)
    ax.legend(loc="best", fontsize=8)
    what = "horizontal path" if plan.mission.dim == 3 else \
        f"path at {plan.mission.altitude_m:g} m altitude"
    ax.set_title(_title(plan, what))
    fig.tight_layout()
    return fig


def _path_3d(plan, sample) -> Figure:
    """3D view of the path, axes east, north, up (Fig. 5)."""
    fig = Figure(figsize=FIGSIZE)
    ax = fig.add_subplot(projection="3d")
    pos = sample.pos_m
    ax.plot(pos[:, 1], pos[:, 0], pos[:, 2], color="tab:blue", linewidth=1.5,
            label="planned path")
    labelled = False
    for (x, y, z), label, _ in _grouped(plan.mission.configurations, ("x_m", "y_m", "z_m")):
        ax.scatter([y], [x], [z], color="tab:orange", s=25, depthshade=False,
                   label="configurations" if not labelled else None)
        labelled = True
        ax.text(y, x, z, "  " + label, fontsize=8)
    ax.set_xlabel("y east [m]")
    ax.set_ylabel("x north [m]")
    ax.set_zlabel("z up [m]")
    ax.set_box_aspect([max(np.ptp(pos[:, i]), 1.0) for i in (1, 0, 2)])
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(_title(plan, "3D path"))
    fig.tight_layout()
    return fig


def _profiles(plan, sample) -> Figure:
    """States (left) and their piecewise-constant controls (right) vs time (Figs. 4, 6, 7)."""
    lim = plan.mission.limits
    deg = math.degrees
    # (label, sampled values, bounds) for the states; (label, control column, scale, bound).
    rows = [(("heading ψ [deg]", np.degrees(np.unwrap(sample.yaw_rad)), ()),
             ("heading rate ψ̇ [deg/s]", 1, deg(1.0), deg(lim.heading_rate_max_rad_s))),
            (("speed V [m/s]", sample.speed_m_s, (lim.speed_min_m_s, lim.speed_max_m_s)),
             ("acceleration V̇ [m/s²]", 2, 1.0, lim.accel_max_m_s2))]
    if plan.mission.dim == 3:
        rows.append((("pitch θ [deg]", np.degrees(sample.pitch_rad),
                      (-deg(lim.pitch_max_rad), deg(lim.pitch_max_rad))),
                     ("pitch rate θ̇ [deg/s]", 0, deg(1.0), deg(lim.pitch_rate_max_rad_s))))
    fig = Figure(figsize=FIGSIZE)
    axes = fig.subplots(len(rows), 2, sharex=True, squeeze=False)
    segments = plan.trajectory.segments
    bounds_t = [s.t0_s for s in segments[1:]]
    edges = np.concatenate([s.t0_s + s.h_s * np.arange(len(s.controls)) for s in segments]
                           + [[plan.trajectory.duration_s]])
    controls = np.vstack([s.controls for s in segments])
    for (state, control), (ax_s, ax_c) in zip(rows, axes, strict=True):
        label, values, bounds = state
        ax_s.plot(sample.t_s, values, color="tab:blue", linewidth=1.2)
        for b in bounds:
            ax_s.axhline(b, **BOUND_STYLE)
        ax_s.set_ylabel(label)
        label, col, scale, bound = control
        ax_c.stairs(controls[:, col] * scale, edges, color="tab:blue", linewidth=1.0,
                    baseline=None)
        for b in (-bound, bound):
            ax_c.axhline(b, **BOUND_STYLE)
        ax_c.set_ylim(-1.25 * bound, 1.25 * bound)
        ax_c.set_ylabel(label)
        for ax in (ax_s, ax_c):
            for t in bounds_t:
                ax.axvline(t, **SEGMENT_STYLE)
            ax.grid(True, linewidth=0.4, alpha=0.5)
    for ax in axes[-1]:
        ax.set_xlabel("time t [s]")
        ax.set_xlim(0.0, plan.trajectory.duration_s)
    for ax in axes[0]:  # name the configuration reached at each segment boundary
        top = ax.secondary_xaxis("top")
        top.set_xticks(bounds_t, labels=[s.end for s in segments[:-1]], fontsize=7)
        top.tick_params(length=2, pad=1)
    axes[0, 0].set_title("states (bounds dashed)", fontsize=10)
    axes[0, 1].set_title("controls, piecewise constant (bounds dashed)", fontsize=10)
    fig.suptitle(_title(plan, "time profiles"))
    fig.tight_layout()
    return fig
