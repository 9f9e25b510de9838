"""A campaign's rows as a table (``flights.csv``, ``flights.jsonl``) and a summary
(``summary.json`` and the terminal table): counts, and for each figure its median, p95
and max over the flights that have it, with the worst flight's id and seed; and per
vehicle (airframe and drag feed-forward) the same few figures side by side."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from tools.campaign.runner import write_atomic

#: the table's columns, in order
COLUMNS = ("flight_id", "seed", "profile", "wind_ned_m_s", "gust_std_m_s", "params",
           "replan_hz", "airframe", "drag_ff", "status", "error", "exit_code",
           "planned_time_s", "flown_time_s", "tracking_rms_m", "tracking_max_m",
           "vertical_rms_m", "estimation_rms_m", "setpoint_rate_hz", "waypoints_reached",
           "waypoints", "max_miss_m", "speed_excess", "accel_excess", "heading_rate_excess",
           "replans", "replan_failures", "replan_latency_p95_ms", "drag_identified_per_s",
           "drag_feed_forward_per_s", "wall_s", "vehicle_s", "log")
#: figures summarised: key, unit, scale for the terminal
FIGURES = (("tracking_rms_m", "cm", 100.0), ("tracking_max_m", "cm", 100.0),
           ("vertical_rms_m", "cm", 100.0), ("estimation_rms_m", "cm", 100.0),
           ("max_miss_m", "cm", 100.0), ("speed_excess", "%", 100.0),
           ("accel_excess", "%", 100.0), ("flown_time_s", "s", 1.0), ("wall_s", "s", 1.0))


def write_tables(rows: list[dict], out: Path) -> list[Path]:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: _cell(r.get(k)) for k in COLUMNS})
    write_atomic(out / "flights.csv", buf.getvalue().encode())
    lines = "".join(json.dumps({k: r.get(k) for k in COLUMNS}) + "\n" for r in rows)
    write_atomic(out / "flights.jsonl", lines.encode())
    return [out / "flights.csv", out / "flights.jsonl"]


def _cell(v):
    if isinstance(v, list):
        return ",".join(f"{x:g}" for x in v)
    if isinstance(v, dict):
        return json.dumps(v, sort_keys=True) if v else ""
    return "" if v is None else v


def summarise(rows: list[dict], total: int) -> dict:
    """Counts and per-figure statistics (median, p95, max, the worst flight)."""
    statuses = [r.get("status") for r in rows]
    out = {"flights": total, "done": len(rows), "ok": statuses.count("ok"),
           "failed": statuses.count("failed"), "error": statuses.count("error"),
           "all_waypoints_reached": sum(1 for r in rows if r.get("waypoints") and
                                        r.get("waypoints_reached") == r.get("waypoints")),
           "all_within_25cm": sum(1 for r in rows if r.get("waypoints") and
                                  r.get("waypoints_reached") == r.get("waypoints") and
                                  isinstance(r.get("max_miss_m"), float) and
                                  r["max_miss_m"] <= 0.25),
           "figures": {}}
    for key, _unit, _scale in FIGURES:
        have = [r for r in rows if isinstance(r.get(key), (int, float))]
        if not have:
            out["figures"][key] = None
            continue
        values = np.array([r[key] for r in have], dtype=float)
        worst = have[int(np.argmax(values))]
        out["figures"][key] = {"n": len(have), "median": float(np.median(values)),
                               "p95": float(np.percentile(values, 95)),
                               "max": float(values.max()),
                               "worst_flight": worst["flight_id"], "worst_seed": worst["seed"]}
    out["by_vehicle"] = [_vehicle_group(rows, frame, ff) for frame, ff in
                         dict.fromkeys((r.get("airframe", "iris"), r.get("drag_ff", "off"))
                                       for r in rows)]
    out["not_ok"] = [{"flight_id": r["flight_id"], "seed": r["seed"], "profile": r["profile"],
                      "status": r["status"], "error": r.get("error", "")}
                     for r in rows if r.get("status") != "ok"][:50]
    return out


def _vehicle_group(rows: list[dict], airframe: str, drag_ff: str) -> dict:
    """One airframe and drag feed-forward: flights, ok, every waypoint reached, and the
    median and worst tracking RMS, waypoint miss and identified drag."""
    group = [r for r in rows if (r.get("airframe", "iris"), r.get("drag_ff", "off"))
             == (airframe, drag_ff)]
    out = {"airframe": airframe, "drag_ff": drag_ff, "flights": len(group),
           "ok": sum(r.get("status") == "ok" for r in group),
           "all_waypoints_reached": sum(1 for r in group if r.get("waypoints") and
                                        r.get("waypoints_reached") == r.get("waypoints"))}
    for key in ("tracking_rms_m", "max_miss_m", "drag_identified_per_s"):
        values = [r[key] for r in group if isinstance(r.get(key), (int, float))]
        out[key] = {"median": float(np.median(values)), "max": float(max(values))} \
            if values else None
    return out


def write_summary(summary: dict, out: Path) -> Path:
    write_atomic(out / "summary.json", json.dumps(summary, indent=2).encode())
    return out / "summary.json"


def text_table(summary: dict) -> str:
    lines = [f"{summary['done']}/{summary['flights']} flights: {summary['ok']} ok, "
             f"{summary['failed']} failed, {summary['error']} error; every waypoint reached "
             f"in {summary['all_waypoints_reached']}",
             f"  {'figure':22s} {'median':>10s} {'p95':>10s} {'max':>10s}  worst flight (seed)"]
    for key, unit, scale in FIGURES:
        f = summary["figures"].get(key)
        if f is None:
            lines.append(f"  {key:22s} {'n/a':>10s}")
            continue
        lines.append(f"  {key:22s} {f['median'] * scale:>7.2f} {unit:2s} "
                     f"{f['p95'] * scale:>7.2f} {unit:2s} {f['max'] * scale:>7.2f} {unit:2s}"
                     f"  {f['worst_flight']} ({f['worst_seed']})")
    groups = summary.get("by_vehicle") or []
    if len(groups) > 1:
        lines.append(f"  {'airframe':10s} {'drag_ff':8s} {'ok':>7s} {'all wp':>7s} "
                     f"{'rms median':>11s} {'rms max':>8s} {'miss max':>9s} {'drag id':>8s}")
        for g in groups:
            rms, miss, drag = g["tracking_rms_m"], g["max_miss_m"], g["drag_identified_per_s"]
            lines.append(
                f"  {g['airframe']:10s} {g['drag_ff']:8s} {g['ok']:>3d}/{g['flights']:<3d} "
                f"{g['all_waypoints_reached']:>7d} "
                + (f"{rms['median'] * 100:>8.1f} cm {rms['max'] * 100:>5.1f} cm" if rms
                   else f"{'n/a':>11s} {'n/a':>8s}")
                + (f" {miss['max'] * 100:>6.1f} cm" if miss else f" {'n/a':>9s}")
                + (f" {drag['median']:>5.3f}/s" if drag else f" {'n/a':>8s}"))
    for r in summary["not_ok"][:10]:
        lines.append(f"  {r['status']:6s} {r['flight_id']} seed {r['seed']} {r['profile']}: "
                     f"{r['error'][:120]}")
    return "\n".join(lines)
