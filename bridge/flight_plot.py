"""The flight against its plan, as PNGs: the path (reference dashed, flown solid, as the
paper's Figures 9-10) and the horizontal tracking error over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def write_flight_plots(trajectory, stats, out_dir: str | Path, title: str = "") -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not stats.truth_path:
        return []
    flown = np.array(stats.truth_path)
    t = np.linspace(0.0, trajectory.duration_s, 2000)
    ref = trajectory.sample(t).pos_ned_m
    files = []

    fig = Figure(figsize=(9, 7), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(ref[:, 1], ref[:, 0], "--", color="0.3", label="reference")
    ax.plot(flown[:, 2], flown[:, 1], "-", color="tab:blue", lw=1.2, label="flown (truth)")
    ax.set_xlabel("y east [m]")
    ax.set_ylabel("x north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"{title}: path flown against the plan")
    path = out / "flight_path.png"
    fig.savefig(path)
    files.append(path)

    fig = Figure(figsize=(10, 4), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(flown[:, 0], 100 * np.array(stats.track_errors_m), lw=0.8)
    ax.set_xlabel("time along the plan [s]")
    ax.set_ylabel("horizontal error [cm]")
    ax.grid(alpha=0.3)
    ax.set_title(f"{title}: tracking error, truth against reference")
    fig.tight_layout()
    path = out / "tracking_error.png"
    fig.savefig(path)
    files.append(path)
    return files
