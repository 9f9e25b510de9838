"""The campaign's HTML report (``DIR/report.html``): one self-contained file, in the
analysis report's style (``tools.analysis.html_report``: figures inlined, no script).

Sections: the counts; per figure its median, p95 and max; the distributions (a box
plot per sensor profile and per wind level, a histogram over all flights); the worst
flights, each with the command that reproduces it exactly; the flights not ok.
"""

from __future__ import annotations

import base64
import html
import io
import math
import shlex
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from tools.analysis.html_report import STYLE, html_table
from tools.campaign.results import FIGURES
from tools.campaign.runner import write_atomic

WORST_SHOWN = 10


def repro_command(spec, row: dict) -> str:
    """The ``mintime demo --lockstep`` command that flies ``row``'s flight again, exactly."""
    args = ["mintime", "demo", "--lockstep", "--mission", spec.mission_ref, "--method",
            spec.method, "--seed", str(row["seed"]), "--profile", row["profile"]]
    wind = row.get("wind_ned_m_s") or [0, 0, 0]
    if any(wind):
        args += ["--wind", ",".join(f"{c:g}" for c in wind)]
    if row.get("gust_std_m_s"):
        args += ["--gusts", f"{row['gust_std_m_s']:g}"]
    for name, value in sorted((row.get("params") or {}).items()):
        args += ["--param", f"{name}={value:g}"]
    if row.get("replan_hz"):
        args += ["--replan", f"{row['replan_hz']:g}"]
        if spec.replan_latency_s is not None:
            args += ["--replan-latency", f"{spec.replan_latency_s:g}"]
    if row.get("airframe", "iris") != "iris":
        args += ["--airframe", row["airframe"]]
    if row.get("drag_ff", "off") != "off":
        args += ["--drag-ff", row["drag_ff"]]
    if spec.stream_rates:
        from bridge.stream_rates import format_rates

        args += ["--stream-rates", format_rates(dict(spec.stream_rates))]
    return shlex.join(args)


def _png(fig: Figure) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f"<img alt='figure' src='data:image/png;base64,{data}'>"


def _wind_label(row: dict) -> str:
    w = row.get("wind_ned_m_s") or [0, 0, 0]
    g = row.get("gust_std_m_s") or 0.0
    hz = row.get("replan_hz") or 0.0
    frame, ff = row.get("airframe", "iris"), row.get("drag_ff", "off")
    return f"{math.hypot(*w):g} m/s" + (f" + {g:g} gusts" if g else "") + \
        (f", replan {hz:g} Hz" if hz else "") + (f", {frame}" if frame != "iris" else "") + \
        (f", drag-ff {ff}" if ff != "off" else "")


def _distributions(rows: list[dict], key: str, unit: str, scale: float) -> str:
    """A box plot per sensor profile and weather, and a histogram per profile."""
    have = [r for r in rows if isinstance(r.get(key), (int, float))]
    if not have:
        return ""
    fig = Figure(figsize=(11, 3.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1)
    groups = sorted({(r["profile"], _wind_label(r)) for r in have})
    ax.boxplot([[scale * r[key] for r in have if (r["profile"], _wind_label(r)) == g]
                for g in groups], tick_labels=[f"{p}\n{w}" for p, w in groups])
    ax.set_title("by sensor profile and wind", fontsize=9)
    ax.set_ylabel(f"{key} [{unit}]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(1, 2, 2)
    for profile in sorted({r["profile"] for r in have}):
        ax.hist([scale * r[key] for r in have if r["profile"] == profile],
                bins=min(30, max(5, len(have) // 3)), alpha=0.6, label=profile)
    ax.legend(fontsize=7)
    ax.set_title("all flights", fontsize=9)
    ax.set_xlabel(f"{key} [{unit}]", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    return f"<h3>{html.escape(key)}</h3>" + _png(fig)


def write_report(spec, rows: list[dict], summary: dict, path: Path) -> Path:
    e = html.escape
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>mintime campaign: "
             f"{e(spec.mission)}</title><style>{STYLE}</style></head><body>",
             f"<h1>Campaign: {e(spec.mission)} ({e(spec.method)})</h1>",
             f"<p>{summary['done']} of {summary['flights']} flights: {summary['ok']} ok, "
             f"{summary['failed']} failed, {summary['error']} error; every waypoint reached "
             f"in {summary['all_waypoints_reached']}. Spec: {e(str(spec.path))}.</p>",
             "<h2>Figures</h2>"]
    head = ["figure", "median", "p95", "max", "worst flight", "seed"]
    body = []
    for key, unit, scale in FIGURES:
        f = summary["figures"].get(key)
        body.append([key, "n/a", "", "", "", ""] if f is None else
                    [key, f"{f['median'] * scale:.2f} {unit}", f"{f['p95'] * scale:.2f} {unit}",
                     f"{f['max'] * scale:.2f} {unit}", f["worst_flight"], f["worst_seed"]])
    parts.append(html_table(head, body))
    parts.append("<h2>Distributions</h2>")
    for key, unit, scale in FIGURES[:4]:
        parts.append(_distributions(rows, key, unit, scale))
    parts.append("<h2>The worst flights (tracking max)</h2>")
    ranked = sorted((r for r in rows if isinstance(r.get("tracking_max_m"), (int, float))),
                    key=lambda r: -r["tracking_max_m"])[:WORST_SHOWN]
    parts.append(html_table(["flight", "seed", "profile", "wind", "tracking max", "status",
                         "reproduce"],
                        [[r["flight_id"], r["seed"], r["profile"], _wind_label(r),
                          f"{100 * r['tracking_max_m']:.2f} cm", r["status"],
                          repro_command(spec, r)] for r in ranked]))
    bad = [r for r in rows if r.get("status") != "ok"]
    if bad:
        parts.append("<h2>Flights not ok</h2>")
        parts.append(html_table(["flight", "seed", "profile", "status", "reason", "log",
                             "reproduce"],
                            [[r["flight_id"], r["seed"], r["profile"], r["status"],
                              r.get("error", ""), r.get("log") or "", repro_command(spec, r)]
                             for r in bad[:100]], [True] * min(100, len(bad))))
    parts.append("</body></html>")
    write_atomic(path, "\n".join(parts).encode())
    return path
