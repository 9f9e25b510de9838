"""The HTML report: one self-contained file (figures inlined as PNG data URIs, styles
inline, no script, nothing fetched), readable offline and mailable.

Sections: the headline figures (one column per log when comparing), then per log the
flight summary (as Flight Review shows it, with the mode timeline), the tracking against
the vehicle's own setpoints, the segments, the constraint checks, the estimation
consistency, the link, the figures and the timeline of modes, commands and events.
"""

from __future__ import annotations

import base64
import html
import tempfile
from pathlib import Path

from tools.analysis.plots import write_comparison_plots, write_flight_plots
from tools.analysis.summary import Analysis, fmt, headline_rows

STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em;
color:#222;max-width:1200px}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;border-bottom:1px solid #ccc}
h3{font-size:1.05em}
table{border-collapse:collapse;margin:.5em 0 1em}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right;font-size:.9em}
th{background:#f3f3f3}td.l,th.l{text-align:left}
tr.bad td{background:#fde8e8}
img{max-width:100%;border:1px solid #eee;margin:.5em 0}
.note{color:#666;font-size:.9em}
"""


def _e(v) -> str:
    return html.escape(str(v))


def html_table(head: list[str], rows: list[list], bad: list[bool] | None = None) -> str:
    out = ["<table><tr>" + "".join(f"<th class='l'>{_e(h)}</th>" if i == 0 else
                                   f"<th>{_e(h)}</th>" for i, h in enumerate(head)) + "</tr>"]
    for k, row in enumerate(rows):
        cls = " class='bad'" if bad and bad[k] else ""
        out.append(f"<tr{cls}>" + "".join(f"<td class='l'>{_e(c)}</td>" if i == 0 else
                                          f"<td>{_e(c)}</td>" for i, c in enumerate(row))
                   + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f"<img alt='{_e(path.stem)}' src='data:image/png;base64,{data}'>"


def _headline(analyses: list[Analysis], labels: list[str]) -> str:
    rows = [[label, *cells] for label, cells in headline_rows([a.result for a in analyses])]
    return html_table(["", *labels], rows)


def _log_section(a: Analysis, label: str, figures: list[Path]) -> str:
    r = a.result
    parts = [f"<h2>{_e(label)}</h2>",
             f"<p class='note'>{_e(r['log'])}: {r['messages']} messages, "
             f"{r['bytes_read']} of {r['bytes_total']} bytes read"
             + ("" if r["complete"] else f"; {_e(r['stopped_at'])}") + "</p>"]
    if r["missing"]:
        parts.append("<ul>" + "".join(f"<li>not computed: <b>{_e(k)}</b>: {_e(v)}</li>"
                                      for k, v in r["missing"].items()) + "</ul>")
    for note in r.get("reader_notes") or []:
        parts.append(f"<p class='note'>reader: {_e(note)}</p>")
    parts += _flight_section(r.get("flight") or {})
    parts += _setpoint_section(r.get("setpoint_tracking") or {})
    if r["segments"]:
        parts.append("<h3>Segments: planned against flown</h3>")
        parts.append(html_table(["segment", "planned (s)", "flown (s)", "difference (s)",
                             "miss (cm)"],
                            [[f"{s['segment']} {s['start']}→{s['end']}", fmt(s["planned_s"]),
                              fmt(s["flown_s"]),
                              fmt(None if s["flown_s"] is None else
                                  s["flown_s"] - s["planned_s"]),
                              fmt(s["miss_m"], scale=100.0)] for s in r["segments"]]))
    if r["constraints"]:
        parts.append("<h3>Limits: the flight and the plan against the mission's bounds"
                     "</h3>")
        parts.append(html_table(
            ["quantity", "bound", "plan's worst", "flown worst", "excess (flown)",
             "at plan time (s)", "segment", "time over (s)", "verdict"],
            [[c["quantity"], fmt(c["bound"], c["unit"], digits=4),
              fmt(c["plan_worst"], c["unit"], digits=4),
              fmt(c["worst"], c["unit"], digits=4), fmt(c["excess"], c["unit"], digits=4),
              fmt(c["at_s"], digits=1), fmt(c["segment"], digits=0),
              fmt(c["time_over_s"], digits=1),
              "the plan is past its bound" if c["plan_violated"] else
              "flown past: the vehicle's tracking" if c["violated"] else "ok"]
             for c in r["constraints"]], [c["plan_violated"] for c in r["constraints"]]))
    est = r["estimation"]
    if est:
        parts.append("<h3>Estimation: EKF against truth</h3>")
        rows = []
        for what in ("position", "velocity", "attitude"):
            for axis, e in est.get(what, {}).items():
                if not isinstance(e, dict):
                    continue
                unit = next((k[4:] for k in e if k.startswith("rms_")), "")
                rows.append([f"{what} {axis}", fmt(e.get(f"rms_{unit}"), unit, digits=4),
                             fmt(e.get(f"max_{unit}"), unit, digits=4),
                             fmt(e.get(f"sigma_mean_{unit}"), unit, digits=4),
                             fmt(e.get("inside_2sigma"), "%", 100.0, 1)])
        parts.append(html_table(["", "RMS", "max", "EKF sigma (mean)", "inside 2 sigma"], rows))
    link = r["link"]
    if link.get("telemetry"):
        parts.append("<h3>Link</h3>")
        sp = link.get("setpoints")
        if sp:
            parts.append(html_table(["setpoints", "count", "rate (Hz)", "jitter (ms)",
                                 "max gap (s)", "wall jitter (ms)", "wall max gap (s)"],
                                [["in the plan", sp["count"], fmt(sp["rate_hz"]),
                                  fmt(sp["jitter_ms"]), fmt(sp["max_gap_s"], digits=3),
                                  fmt(sp["wall_jitter_ms"]),
                                  fmt(sp["wall_max_gap_s"], digits=3)]]))
        loss = link.get("loss", {})
        parts.append(f"<p>Vehicle packets received {loss.get('received')}, lost "
                     f"{_e(loss.get('lost'))} ({fmt(loss.get('fraction'), '%', 100.0)}).</p>")
        parts.append(html_table(["message", "count", "rate (Hz)", "max gap (s)",
                             "max gap wall (s)"],
                            [[k, v["count"], fmt(v["rate_hz"]), fmt(v["max_gap_s"]),
                              fmt(v["max_gap_wall_s"])] for k, v in link["telemetry"].items()]))
    if figures:
        parts.append("<h3>Figures</h3>")
        parts.extend(_img(p) for p in figures)
    if r["timeline"]:
        parts.append("<h3>Timeline</h3>")
        parts.append(html_table(["plan time (s)", "vehicle time (s)", "kind", "what"],
                            [[fmt(e["plan_t_s"], digits=2), fmt(e["t_s"], digits=2),
                              e["kind"], e["text"]] for e in r["timeline"]],
                            [e["kind"] in ("warning", "error", "fatal")
                             for e in r["timeline"]]))
    return "\n".join(parts)


def _flight_section(f: dict) -> list[str]:
    if not f:
        return []
    rows = [[label, value] for label, value in (
        ("vehicle", f.get("vehicle") or "n/a"), ("software", f.get("software") or "n/a"),
        ("airframe", f.get("airframe") or "n/a"),
        ("log duration", fmt(f["log_duration_s"], "s", digits=1)),
        ("flight time (armed)", fmt(f["flight_time_s"], "s", digits=1)),
        ("distance", fmt(f["distance_m"], "m", digits=1)),
        ("max speed", fmt(f["max_speed_m_s"], "m/s")),
        ("max speed horizontal", fmt(f["max_speed_horizontal_m_s"], "m/s")),
        ("max speed up", fmt(f["max_speed_up_m_s"], "m/s")),
        ("max speed down", fmt(f["max_speed_down_m_s"], "m/s")),
        ("max tilt", fmt(f["max_tilt_deg"], "deg", digits=1)))]
    parts = ["<h3>Flight</h3>", html_table(["", "value"], rows)]
    if f.get("sources"):
        parts.append("<p class='note'>from: " + _e("; ".join(
            f"{k}: {v}" for k, v in f["sources"].items())) + "</p>")
    if f["modes"]:
        parts.append(html_table(["mode", "armed", "from (s)", "to (s)", "duration (s)",
                                 "position-controlled"],
                                [[m["mode"], fmt(m["armed"]), fmt(m["from_s"], digits=2),
                                  fmt(m["to_s"], digits=2), fmt(m["duration_s"], digits=2),
                                  fmt(m["position_controlled"])] for m in f["modes"]]))
    events = f["failsafes"] + f["warnings"]
    if events:
        parts.append(html_table(["time (s)", "level", "failsafe or warning"],
                                [[fmt(e["t_s"], digits=2), e["level"], e["text"]]
                                 for e in sorted(events, key=lambda e: e["t_s"])],
                                [True] * len(events)))
    return parts


def _setpoint_section(sp: dict) -> list[str]:
    parts = []
    pos = sp.get("position")
    if pos:
        parts.append("<h3>Tracking against the vehicle's setpoints</h3>")
        parts.append(f"<p class='note'>reference: {_e(pos['reference'])}; "
                     f"{_e(pos['interpolation'])}; times: vehicle clock (s)</p>")
    for key in ("position", "offboard", "plan"):
        block = sp.get(key)
        if not block or (key == "offboard" and pos and block["counted"] == pos["counted"]):
            continue
        spans = ", ".join(f"{fmt(a, digits=1)}-{fmt(b, digits=1)} s"
                          for a, b in block.get("spans_s", []))
        parts.append(f"<p class='note'>counted while {_e(block['counted'])} ({_e(spans)})"
                     "</p>")
        rows = []
        for name in ("truth", "estimate"):
            b = block.get(name)
            if not b:
                continue
            for axis in ("n", "e", "d", "horizontal", "vertical"):
                rows.append([f"{name} {axis}", fmt(b[axis]["rms_m"], "cm", 100.0),
                             fmt(b[axis]["max_m"], "cm", 100.0),
                             fmt(b[axis]["max_at_s"], digits=2)])
        parts.append(html_table(["", "RMS", "max", "at (s)"], rows))
    att = sp.get("attitude")
    if att:
        parts.append(f"<p class='note'>attitude: {_e(att['source'])} against "
                     f"{_e(att['reference'])}, while {_e(att['counted'])}</p>")
        parts.append(html_table(["", "RMS", "max", "at (s)"],
                                [[a, fmt(att[a]["rms_deg"], "deg"),
                                  fmt(att[a]["max_deg"], "deg"),
                                  fmt(att[a]["max_at_s"], digits=2)]
                                 for a in ("roll", "pitch", "yaw")]))
    return parts


def write_report(analyses: list[Analysis], labels: list[str], path: str | Path) -> Path:
    """Write the report of one or more analysed logs to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="mintime-report-") as tmp:
        body = [f"<h1>Flight analysis: {_e(', '.join(labels))}</h1>", _headline(analyses,
                                                                                labels)]
        if len(analyses) > 1:
            body.append("<h2>Comparison</h2>")
            body.extend(_img(p) for p in write_comparison_plots(
                [a.data for a in analyses], labels, Path(tmp) / "compare"))
        for k, (a, label) in enumerate(zip(analyses, labels, strict=True)):
            figs = write_flight_plots(a.data, Path(tmp) / f"log{k}")
            body.append(_log_section(a, label, figs))
        doc = ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
               "<meta name='viewport' content='width=device-width, initial-scale=1'>"
               "<link rel='icon' href='data:,'>"
               f"<title>mintime analyze: {_e(', '.join(labels))}</title>"
               f"<style>{STYLE}</style></head><body>\n" + "\n".join(body)
               + "\n</body></html>\n")
    tmp_path = path.with_name(path.name + ".tmp")
    tmp_path.write_text(doc, encoding="utf-8")
    tmp_path.replace(path)
    return path
