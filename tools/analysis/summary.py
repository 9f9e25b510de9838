"""One log → its figures as a dict with stable keys (``--json``), and the terminal summary.

Top-level keys (always present; None/NaN-free: what cannot be computed is None and the
reason is in ``missing``):

``log``, ``complete``, ``stopped_at``, ``messages``, ``bytes_read``, ``bytes_total``,
``mission``, ``duration_s`` (the log's duration, ``flight.log_duration_s``: a ULog's as
Flight Review shows it, its last data stamp less its header's), ``data_span_s`` (the span
the telemetry covers), ``planned_time_s``, ``flown_time_s``, ``recovered_fraction``,
``tracking_rms_m``, ``tracking_max_m``, ``tracking_max_at_s`` (horizontal, truth against
reference; the estimate where the log has no truth, a PX4 flight: ``tracking_against``
says which), ``vertical_rms_m``, ``heading_rms_deg``, ``estimate_tracking_rms_m``
(estimate against reference), ``setpoint_tracking_window``, ``setpoint_tracking_rms_m``,
``setpoint_tracking_max_m``, ``setpoint_tracking_vertical_rms_m`` (the estimate against
the setpoints in OFFBOARD, armed, in the air, while the plan is flown; else in all of
OFFBOARD; else in the modes ``setpoint_tracking`` counts: the figure every log kind has,
and the one to compare our MCAP and PX4's ULog of one flight by, side by side in one
window: ``lend_plan_window``), ``estimation_rms_m`` (3D position, estimate against
truth), ``estimation_inside_2sigma`` (position, mean over N/E/D), ``setpoint_rate_hz``,
``setpoint_jitter_ms``, ``link_loss_fraction``, ``segments``, ``vehicle_mission`` (a
ground-station mission's waypoints, fence margin and MISSION_ITEM_REACHED; {} without
one), ``waypoints_reached`` (segment ends reached), ``fence_margin_m``,
``last_waypoint_s`` (a mission's time from the takeoff hover to its last waypoint: the
vehicle's MISSION_ITEM_REACHED, or the plan's arrival), ``constraints``,
``violations``, ``tracking``, ``estimation``, ``link``, ``timeline``, ``missing``;
``replans``, ``replan_failures``, ``replan_latency_p50_ms``, ``replan_latency_p95_ms``
(vehicle ms) and ``replanning`` for a flight replanned in flight (``--replan``; None and
{} otherwise): its headline tracking is then against the setpoints it flew;
``drag_identified_per_s``, ``drag_feed_forward_per_s``,
``acceleration_feed_forward_gain`` and ``vehicle_response`` (the drag the bridge
identified in flight, the feed-forward it flew and the scale of the plan's acceleration
in it, ``/vehicle/response``; None without one).

And for every log kind (our MCAP, a PX4 ULog, a MAVLink tlog; ``log_format``): ``format``,
``reader_notes`` (what the reader skipped), ``flight`` (``flight_summary``: duration,
flight time, distance, speeds, tilt, vehicle, software, mode timeline, failsafes,
warnings), ``setpoint_tracking`` (``setpoint_tracking``: position and attitude against
the vehicle's own setpoints), ``sources`` (the topics each series came from) and
``tracking_against``: what the headline ``tracking_*`` figures compare, ``"plan
(truth)"`` for our MCAP (``"plan (estimate)"`` without SIM_STATE, ``"setpoints, replanned
(...)"`` for a flight replanned in flight), else the setpoints against the truth (a SITL's
ground truth) or the estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from tools.analysis import metrics
from tools.analysis.flight_data import CHANNELS, FIELDS, FlightData, load_flight
from tools.analysis.flight_summary import flight_summary
from tools.analysis.flight_summary import text_lines as flight_text_lines
from tools.analysis.heap import give_back
from tools.analysis.log_format import detect
from tools.analysis.setpoint_tracking import setpoint_tracking


@dataclass
class Analysis:
    data: FlightData
    result: dict
    #: channel CSVs written as the log was read (``csv_dir`` of a tlog), else []
    csv_streamed: list = field(default_factory=list)


def analyze(path: str | Path, window_s: float = 1.0, tolerance: float = 0.01, *,
            every_channel: bool = False, csv_dir: Path | None = None) -> Analysis:
    """Read and analyse one log (LogFileError if it cannot be read at all);
    ``every_channel``: keep every channel's payloads (for ``csv_export``); without it the
    channels are let go once the figures are computed (``RecoveredLog.release``): the
    series in ``data`` are what plots and reports draw. ``csv_dir``: a tlog's channels
    are written there as CSV while it is read (``csv_export.StreamedCsv``: nothing kept
    for them; ``csv_streamed``); any other log keeps every channel for ``write_csv``."""
    streamed: list = []
    if csv_dir is not None and detect(path) == "tlog":
        fd = read_flight(path, csv_to=(csv_dir, streamed))
    elif every_channel or csv_dir is not None:
        every_channel = True
        fd = read_flight(path, every_channel=True)
    else:
        # the one-argument call is what a test's stand-in takes
        fd = read_flight(path)
    log = fd.log
    if not every_channel:
        give_back(collect=False)   # the big channels' pages, let go once read (load_flight)
    failed: dict[str, str] = {}

    def guarded(name: str, fn, *args, default=None):
        # A log can hold anything (another tool's file, a hand-edited one): a section
        # that cannot be computed from it is reported, and the others still are.
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001 - reported in "missing"
            failed[name] = f"could not be computed from this log: {type(exc).__name__}: {exc}"
            return {} if default is None else default

    track = guarded("tracking", metrics.tracking, fd)
    est = guarded("estimation", metrics.estimation, fd)
    link = guarded("link", metrics.link, fd)
    cons = guarded("constraints", metrics.constraints, fd, window_s, tolerance, default=[])
    segments = guarded("segments", metrics.segments, fd, default=[])
    vehicle_mission = guarded("mission", metrics.mission, fd, segments)
    flight = guarded("flight", flight_summary, fd)
    replan = guarded("replanning", metrics.replanning, fd)
    sp_track = guarded("setpoint_tracking", setpoint_tracking, fd)
    missing = {**fd.missing, **failed}
    if log.format != "mcap":
        # Our own vehicle's autopilot (the paper's, Eq. 27-32) commands torques, not an
        # attitude setpoint: only other logs lack something here.
        if "attitude" not in sp_track and "attitude_setpoints" not in missing:
            missing["attitude_tracking"] = ("no attitude setpoints and attitude estimate "
                                            "to compare while armed")
        if "position" not in sp_track and "position_setpoints" not in missing:
            missing["setpoint_tracking"] = ("no position setpoint brackets a flown sample "
                                            "while armed in a position-controlled mode")
    if "truth" not in track and fd.trajectory is not None and "truth" not in missing:
        missing["tracking"] = "no truth samples inside the plan window"
    if not est and "truth" not in missing:
        missing["estimation"] = "no estimate and truth samples to compare"
    # The headline tracking: the truth against the plan (or, replanned in flight, the
    # setpoints it flew: metrics.tracking), else the estimate (a real vehicle, PX4 SITL:
    # no SIM_STATE); without a plan, the same against the vehicle's setpoints.
    replanned = metrics.replanned(fd)
    head_name = next((n for n in ("truth", "estimate") if n in track), None)
    head = track.get(head_name, {})
    against = (f"{'setpoints, replanned' if replanned else 'plan'} ({head_name})"
               if head_name else None)
    sp_pos = sp_track.get("position", {})
    if not head and fd.trajectory is None:
        for name in ("truth", "estimate"):
            if name in sp_pos:
                head = sp_pos[name]
                # the topic's name, without what the loader says about it
                against = f"{str(sp_pos['reference']).split(' (')[0]} ({name})"
                break
    h = head.get("horizontal", {})
    eh = track.get("estimate", {}).get("horizontal", {})
    pos = est.get("position", {})
    inside = [pos[a]["inside_2sigma"] for a in "ned" if "inside_2sigma" in pos.get(a, {})]
    sp = link.get("setpoints", {})
    t0 = fd.execution.t0_vehicle_s if fd.execution else None
    result = {
        "log": str(log.path),
        "format": log.format,
        "complete": log.complete,
        "stopped_at": log.stopped_at,
        "messages": log.messages,
        "bytes_read": log.bytes_read,
        "bytes_total": log.bytes_total,
        "mission": (fd.trajectory.metadata.get("mission") if fd.trajectory else None),
        "duration_s": flight.get("log_duration_s", metrics.duration_s(fd)),
        "data_span_s": metrics.duration_s(fd),
        "planned_time_s": fd.trajectory.duration_s if fd.trajectory else None,
        "flown_time_s": metrics.flown_time_s(fd),
        "recovered_fraction": metrics.recovered_fraction(fd),
        "tracking_against": against,
        "tracking_rms_m": h.get("rms_m"),
        "tracking_max_m": h.get("max_m"),
        "tracking_max_at_s": h.get("max_at_s"),
        "vertical_rms_m": head.get("vertical", {}).get("rms_m"),
        "heading_rms_deg": head.get("heading", {}).get("rms_deg"),
        "estimate_tracking_rms_m": eh.get("rms_m"),
        "estimation_rms_m": pos.get("rms_3d_m"),
        "estimation_inside_2sigma": sum(inside) / len(inside) if inside else None,
        **setpoint_headline(sp_track),
        "setpoint_rate_hz": sp.get("rate_hz"),
        "setpoint_jitter_ms": sp.get("jitter_ms"),
        "link_loss_fraction": link.get("loss", {}).get("fraction"),
        "segments": segments,
        "vehicle_mission": vehicle_mission,
        "waypoints_reached": sum(1 for s in segments if s["reached"]) if segments else None,
        "fence_margin_m": vehicle_mission.get("fence", {}).get("min_margin_m"),
        "last_waypoint_s": vehicle_mission.get("last_waypoint_s"),
        "replans": replan.get("replans"),
        "replan_failures": replan.get("failures"),
        "replan_latency_p50_ms": replan.get("latency_p50_ms"),
        "replan_latency_p95_ms": replan.get("latency_p95_ms"),
        "replanning": replan,
        "vehicle_response": fd.response,
        "drag_identified_per_s": (fd.response or {}).get("drag_per_s"),
        "drag_feed_forward_per_s": (fd.response or {}).get("feed_forward_per_s"),
        "acceleration_feed_forward_gain": (fd.response or {}).get("accel_gain"),
        "constraints": cons,
        "violations": [c for c in cons if c["violated"]],
        "tracking": track,
        "estimation": est,
        "link": link,
        "timeline": [{"t_s": t, "plan_t_s": (t - t0) if t0 is not None else None,
                      "kind": kind, "text": text} for t, kind, text in fd.events],
        "flight": flight,
        "setpoint_tracking": sp_track,
        "sources": fd.sources,
        "reader_notes": log.notes,
        "missing": missing,
    }
    if not every_channel:
        log.release()
        give_back(collect=False)   # what follows (figures) grows into the channels' pages
    return Analysis(fd, _json_safe(result), streamed)


def setpoint_headline(sp_track: dict) -> dict:
    """The headline setpoint figures (``setpoint_tracking_*``): the estimate against the
    setpoints in OFFBOARD while the plan is flown (``plan``), else in all of OFFBOARD
    (``offboard``), else in the modes the ``position`` block counts; the window named."""
    name = next((k for k in ("plan", "offboard", "position") if sp_track.get(k, {}).get(
        "estimate")), None)
    block = sp_track.get(name, {})
    est = block.get("estimate", {})
    return {"setpoint_tracking_window": _window_text(name, block, est),
            "setpoint_tracking_rms_m": est.get("horizontal", {}).get("rms_m"),
            "setpoint_tracking_max_m": est.get("horizontal", {}).get("max_m"),
            "setpoint_tracking_vertical_rms_m": est.get("vertical", {}).get("rms_m")}


def _window_text(name: str | None, block: dict, est: dict) -> str | None:
    """Where the headline setpoint figures were counted, short: the modes and the
    vehicle-clock span of the samples counted."""
    if not est:
        return None
    what = {"plan": "plan, OFFBOARD", "offboard": "OFFBOARD"}.get(name, "position modes")
    if name == "position" and not str(block.get("counted", "")).startswith("armed in a "):
        what = "OFFBOARD" if "OFFBOARD" in str(block.get("counted")) else "all"
    spans = sum(1 for a, b in block.get("spans_s", []) if a is None or b is None or b > a)
    return (f"{what}{f' ({spans} spans)' if spans > 1 else ''} "
            f"{est['from_s']:.1f}-{est['to_s']:.1f} s")


#: the median distance (m) within which two logs' estimates over a plan window are one
#: flight's (our MCAP's LOCAL_POSITION_NED and PX4's vehicle_local_position are one EKF:
#: they differ by its float32 and the stamps' milliseconds)
SAME_FLIGHT_M = 0.25


def lend_plan_window(analyses: list[Analysis], labels: list[str]) -> None:
    """Side by side: a log without a plan (PX4's ULog) of the flight another log (our
    MCAP) flew a plan in is given that plan window for its setpoint tracking (``plan``,
    the headline ``setpoint_tracking_*``), so both count the same vehicle-clock span.
    The same flight: their estimates agree there (``SAME_FLIGHT_M``); a log of another
    flight, or on another clock (a ULog stamped with the Unix time), is left as it is."""
    from tools.analysis.setpoint_tracking import plan_block

    donors = [(a, label) for a, label in zip(analyses, labels, strict=True)
              if a.data.plan_window is not None]
    for a in analyses:
        if a.data.plan_window is not None or not donors or a.data.position_targets is None:
            continue
        for donor, label in donors:
            window = donor.data.plan_window
            apart = metrics.estimates_apart_m(a.data, donor.data, window)
            if apart is None or apart > SAME_FLIGHT_M:
                continue
            block = plan_block(a.data, window, f"the plan window of {label}")
            if block is None:
                continue
            block["same_flight"] = {"log": label, "estimates_apart_median_m": apart}
            sp = a.result["setpoint_tracking"]
            sp["plan"] = _json_safe(block)
            a.result.update(setpoint_headline(sp))
            break


def read_flight(path: str | Path, every_channel: bool = False,
                csv_to: tuple | None = None) -> FlightData:
    """The series of one log of any kind (``log_format.detect``); LogFileError if it is
    none, or cannot be read at all. The payloads kept: those the figures read
    (``flight_data.CHANNELS``; the big ones let go once their series are built, and of
    a tlog only the fields read, ``flight_data.FIELDS``), or with ``every_channel`` all
    of them. ``csv_to``: (folder, list) for a tlog: every channel's CSV written into the
    folder as it is read, the files appended to the list."""
    keep = None if every_channel else CHANNELS.__contains__
    kind = detect(path)
    if kind == "ulog":
        from tools.analysis.ulog_flight import TOPICS, load_ulog_flight
        from tools.analysis.ulog_reader import read_ulog

        return load_ulog_flight(*read_ulog(path, None if every_channel else TOPICS))
    if kind == "tlog":
        from tools.analysis.tlog_reader import read_tlog

        if csv_to is None:
            log = read_tlog(path, keep, None if every_channel else FIELDS)
        else:
            from tools.analysis.csv_export import StreamedCsv, write_reshaped

            sink = StreamedCsv(csv_to[0])
            try:
                log = read_tlog(path, keep, FIELDS, sink)
            finally:
                csv_to[1].extend(sink.close())
            if sink.reshaped:   # a channel of rows of two shapes: its CSV from a second read
                csv_to[1].extend(write_reshaped(read_tlog(path, sink.reshaped.__contains__),
                                                sink))
    else:
        from tools.analysis.log_reader import read_log

        log = read_log(path, keep)
    give_back(collect=False)   # what reading left free: the series grow into it
    return load_flight(log, release=not every_channel)


def _json_safe(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    if hasattr(v, "item"):  # numpy scalars
        return _json_safe(v.item())
    return v


def fmt(v, unit: str = "", scale: float = 1.0, digits: int = 2) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return f"{v * scale:.{digits}f}{(' ' + unit) if unit else ''}"
    return str(v)


#: The headline rows: (label, key, unit, scale, digits), shared by text, HTML, comparison.
HEADLINE = (
    ("log format", "format", "", 1.0, 0),
    ("mission", "mission", "", 1.0, 0),
    ("log complete", "complete", "", 1.0, 0),
    ("recovered (share of plan)", "recovered_fraction", "%", 100.0, 1),
    ("planned time", "planned_time_s", "s", 1.0, 2),
    ("flown time", "flown_time_s", "s", 1.0, 2),
    ("time to the last waypoint", "last_waypoint_s", "s", 1.0, 2),
    ("tracking against", "tracking_against", "", 1.0, 0),
    ("tracking RMS (horizontal)", "tracking_rms_m", "cm", 100.0, 2),
    ("tracking max (horizontal)", "tracking_max_m", "cm", 100.0, 2),
    ("  when (plan / log time)", "tracking_max_at_s", "s", 1.0, 1),
    ("vertical RMS", "vertical_rms_m", "cm", 100.0, 2),
    ("heading RMS", "heading_rms_deg", "deg", 1.0, 2),
    ("estimate vs reference RMS", "estimate_tracking_rms_m", "cm", 100.0, 2),
    ("estimate vs setpoints in", "setpoint_tracking_window", "", 1.0, 0),
    ("  RMS (horizontal)", "setpoint_tracking_rms_m", "cm", 100.0, 2),
    ("  max (horizontal)", "setpoint_tracking_max_m", "cm", 100.0, 2),
    ("  RMS (vertical)", "setpoint_tracking_vertical_rms_m", "cm", 100.0, 2),
    ("estimation RMS (3D)", "estimation_rms_m", "cm", 100.0, 2),
    ("estimate inside 2 sigma", "estimation_inside_2sigma", "%", 100.0, 1),
    ("setpoint rate", "setpoint_rate_hz", "Hz", 1.0, 2),
    ("setpoint jitter", "setpoint_jitter_ms", "ms", 1.0, 2),
    ("link loss", "link_loss_fraction", "%", 100.0, 2),
    ("replans in flight", "replans", "", 1.0, 0),
    ("  kept the plan being flown", "replan_failures", "", 1.0, 0),
    ("  latency p50", "replan_latency_p50_ms", "ms", 1.0, 1),
    ("  latency p95", "replan_latency_p95_ms", "ms", 1.0, 1),
    ("drag identified in flight", "drag_identified_per_s", "1/s", 1.0, 3),
    ("  feed-forward flown", "drag_feed_forward_per_s", "1/s", 1.0, 3),
    ("  plan acceleration scaled", "acceleration_feed_forward_gain", "x", 1.0, 2),
)


MAX_TIMELINE_LINES = 20


def headline_rows(results: list[dict]) -> list[tuple[str, list[str]]]:
    """The HEADLINE rows, one formatted cell per result (terminal, comparison, HTML)."""
    return [(label, [fmt(r.get(key), unit, scale, digits) for r in results])
            for label, key, unit, scale, digits in HEADLINE]


def text_summary(r: dict) -> str:
    lines = [f"{r['log']}: {r['messages']} messages"
             + ("" if r["complete"] else f" recovered; {r['stopped_at']}")]
    lines += [f"  {label:28s} {cells[0]}" for label, cells in headline_rows([r])]
    if r.get("flight"):
        lines += flight_text_lines(r["flight"])
    lines += _setpoint_lines(r.get("setpoint_tracking") or {})
    if r["segments"]:
        lines.append("  segments (planned -> flown, miss):")
        for s in r["segments"]:
            lines.append(f"    {s['segment']:2d} {s['start']}->{s['end']}: "
                         f"{fmt(s['planned_s'], 's')} -> {fmt(s['flown_s'], 's')}, "
                         f"miss {fmt(s['miss_m'], 'cm', 100.0)}"
                         + ("  (not reached)" if s.get("reached") is False else ""))
    mis = r.get("vehicle_mission") or {}
    if mis.get("waypoints"):
        lines.append(f"  mission ({mis['items']} items from {mis['source']}; ends "
                     f"{mis['end']}): {r['waypoints_reached']}/{len(mis['waypoints'])} "
                     "waypoints reached")
        for w in mis["waypoints"]:
            lines.append(f"    {w['name']:8s} at {fmt(w['arrival_s'], 's')}, miss "
                         f"{fmt(w['miss_m'], 'cm', 100.0)}"
                         + ("  (not reached)" if w["reached"] is False else ""))
        if mis.get("skipped"):
            lines.append("    not used: " + "; ".join(mis["skipped"]))
    if mis.get("fence"):
        f = mis["fence"]
        lines.append(f"  fence: flown margin {fmt(f['min_margin_m'], 'm')} to {f['boundary']}"
                     f" at {fmt(f['at_s'], 's')}" + ("  BREACHED" if f["breached"] else ""))
    if mis.get("items_reached"):
        lines.append("  vehicle reported items reached: "
                     + ", ".join(str(x["seq"]) for x in mis["items_reached"]))
    if r["constraints"]:
        lines.append("  limits (flown worst / the plan's worst / the bound):")
        for c in r["constraints"]:
            lines.append(f"    {c['quantity']:26s} {fmt(c['worst'], c['unit'], digits=4)} / "
                         f"{fmt(c['plan_worst'], c['unit'], digits=4)} / "
                         f"{fmt(c['bound'], c['unit'], digits=4)}  {_limit_verdict(c)}")
    shown = [e for e in r["timeline"] if e["kind"] in ("mode", "warning", "error", "fatal")]
    if shown:
        lines.append("  timeline (modes, warnings; plan time):")
        for e in shown[:MAX_TIMELINE_LINES]:
            when = fmt(e["plan_t_s"], "s", digits=2) if e["plan_t_s"] is not None \
                else fmt(e["t_s"], "s (vehicle)", digits=2)
            lines.append(f"    {when:>12s}  {e['kind']:7s} {e['text']}")
        if len(shown) > MAX_TIMELINE_LINES:
            lines.append(f"    ... {len(shown) - MAX_TIMELINE_LINES} more in --json / --report")
    asked = (r.get("link") or {}).get("stream_rates_asked")
    if asked:
        results = asked.get("results") or {}
        lines.append("  stream rates the bridge asked for (Hz; 0: stopped): " + ", ".join(
            f"{name}={hz:g}" + ("" if results.get(name) == "ACCEPTED"
                                else f" ({results.get(name, 'no answer')})")
            for name, hz in (asked.get("asked_hz") or {}).items()))
    for note in r.get("reader_notes") or []:
        lines.append(f"  reader: {note}")
    for what, why in r["missing"].items():
        lines.append(f"  not computed: {what}: {why}")
    return "\n".join(lines)


def _setpoint_lines(sp: dict) -> list[str]:
    lines = []
    pos = sp.get("position")
    if pos:
        lines.append(f"  against the setpoints ({pos['reference']}):")
    for key, title in (("position", "counted"), ("offboard", "in OFFBOARD"),
                       ("plan", "while the plan is flown")):
        block = sp.get(key)
        if not block or (key == "offboard" and block.get("counted") == (pos or {}).get(
                "counted")):
            continue   # the OFFBOARD block of setpoints flown only there: the one above
        lines.append(f"    {title}: {block['counted']}; spans (vehicle s) "
                     + ", ".join(f"{fmt(a, digits=1)}-{fmt(b, digits=1)}"
                                 for a, b in block.get("spans_s", [])))
        for name in ("truth", "estimate"):
            b = block.get(name)
            if b:
                lines.append(
                    f"      {name:9s} horizontal RMS {fmt(b['horizontal']['rms_m'], 'cm', 100.0)}"
                    f", max {fmt(b['horizontal']['max_m'], 'cm', 100.0)} at "
                    f"{fmt(b['horizontal']['max_at_s'], 's', digits=1)}; vertical RMS "
                    f"{fmt(b['vertical']['rms_m'], 'cm', 100.0)} over "
                    f"{fmt(b['counted_s'], 's', digits=1)} ({b['samples']} samples, "
                    f"{fmt(b['from_s'], digits=1)}-{fmt(b['to_s'], digits=1)} s)")
    att = sp.get("attitude")
    if att:
        lines.append(f"  attitude against {att['reference']}: " + ", ".join(
            f"{a} RMS {fmt(att[a]['rms_deg'], 'deg')} (max {fmt(att[a]['max_deg'], 'deg')})"
            for a in ("roll", "pitch", "yaw")))
    return lines


def _limit_verdict(c: dict) -> str:
    """One constraint line's verdict: the plan past its bound is the planner's fault; the
    flight past it with the plan within is the vehicle's tracking, by how much."""
    if c.get("plan_violated"):
        return "THE PLAN IS PAST ITS BOUND"
    if not c["violated"]:
        return "ok"
    where = (f" at t {c['at_s']:.1f} s (segment {c['segment']})"
             if c["at_s"] is not None else "")
    return (f"flown {100 * c['excess'] / c['bound']:.1f} % past{where}: the vehicle's "
            f"tracking, the plan is within")
