"""`mintime analyze` on a real PX4 log (ULog), checked against an independent computation
with pyulog and numpy (``ulog_figures``): the flight summary, the tracking against the
vehicle's own setpoints; cut and incomplete logs, and logs with nothing logged.

The log is PX4's own (``tests/data/ulog/``, from pyulog's test set, with its licence).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import ulog_figures as uf
from browser import chromium, console_errors, needs_chromium, png_ok, render
from px4_ulog_shapes import flight
from pyulog import ULog
from scipy.spatial.transform import Rotation
from ulog_writer import Topic, records, write_ulog

from tools.analysis.log_format import LogFileError
from tools.analysis.summary import analyze

ROOT = Path(__file__).resolve().parents[1]
EVENTS = ROOT / "tests" / "data" / "ulog" / "sample_px4_events.ulg"  # SITL: takeoff, RTL


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", "analyze", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_flight_summary_is_what_pyulog_reads():
    ulog = ULog(str(EVENTS))
    t0 = ulog.start_timestamp
    lp = uf.topic(ulog, "vehicle_local_position")
    r = analyze(EVENTS).result
    f = r["flight"]
    assert r["format"] == "ulog" and r["complete"] is True
    assert f["max_speed_horizontal_m_s"] == pytest.approx(
        np.max(np.hypot(lp["vx"], lp["vy"])), rel=1e-6)
    assert f["max_speed_up_m_s"] == pytest.approx(np.max(-lp["vz"]), rel=1e-6)
    assert f["max_speed_down_m_s"] == pytest.approx(np.max(lp["vz"]), rel=1e-6)
    assert f["distance_m"] == pytest.approx(np.sum(np.linalg.norm(np.diff(uf.xyz(lp), axis=0),
                                                                  axis=1)), rel=1e-6)
    assert f["max_tilt_deg"] == pytest.approx(uf.tilt_deg(ulog), abs=1e-3)
    armed = [(t, a) for t, _, a in uf.changes(ulog)]
    on = next(t for t, a in armed if a)
    off = next(t for t, a in armed if not a and t > on)
    assert f["flight_time_s"] == pytest.approx(off - on, abs=1e-6)
    assert [m["mode"] for m in f["modes"]] == ["AUTO_LOITER", "AUTO_TAKEOFF", "AUTO_LOITER",
                                              "AUTO_RTL", "AUTO_LOITER"]
    assert f["modes"][1]["from_s"] == pytest.approx(on)
    # the log's duration as Flight Review shows it, one figure in both places
    assert f["log_duration_s"] == pytest.approx((ulog.last_timestamp - t0) * 1e-6, abs=1e-6)
    assert r["duration_s"] == f["log_duration_s"]
    assert f["software"].startswith("v1.15.0") and "PX4_SITL" in f["vehicle"]
    texts = [e["text"] for e in r["timeline"]]
    # PX4's events, decoded with the definitions the log carries (nothing downloaded)
    assert any("Takeoff detected" in t for t in texts)
    assert any("RTL: start return" in t for t in texts)
    assert any("GPS fix too low" in w["text"] for w in f["warnings"])
    assert set(r["sources"]) >= {"estimate", "attitude", "position_setpoints",
                                 "attitude_setpoints", "modes", "events"}


def test_the_topics_read_alone_give_the_whole_logs_figures():
    """The analysis loads only the topics it reads (``ulog_flight.TOPICS``: 9 of this
    log's 69); every figure is what loading them all (``--csv``) gives."""
    from tools.analysis.summary import read_flight

    assert len(read_flight(EVENTS).log.native.data_list) == 9
    assert len(read_flight(EVENTS, every_channel=True).log.native.data_list) == 69
    assert analyze(EVENTS).result == analyze(EVENTS, every_channel=True).result


def test_position_tracking_against_trajectory_setpoint():
    ulog = ULog(str(EVENTS))
    t, est = uf.estimate(ulog)
    t_sp, sp = uf.setpoints(ulog)
    want = uf.tracking(t, est, t_sp, sp, uf.counted(ulog, t))
    r = analyze(EVENTS).result
    block = r["setpoint_tracking"]["position"]["estimate"]
    assert r["setpoint_tracking"]["position"]["reference"] == "trajectory_setpoint"
    assert block["horizontal"]["rms_m"] == pytest.approx(want["h"], rel=1e-9)
    assert block["horizontal"]["max_m"] == pytest.approx(want["max"], rel=1e-9)
    assert block["vertical"]["max_m"] == pytest.approx(want["v_max"], rel=1e-9)
    assert block["samples"] == want["n"]
    assert r["tracking_against"] == "trajectory_setpoint (estimate)"
    assert r["tracking_rms_m"] == block["horizontal"]["rms_m"]
    assert r["missing"]["truth"].startswith("no vehicle_local_position_groundtruth")


def test_attitude_tracking_against_the_attitude_setpoint():
    ulog = ULog(str(EVENTS))
    att = uf.topic(ulog, "vehicle_attitude")
    sp = uf.topic(ulog, "vehicle_attitude_setpoint")

    def euler(d, p):  # scipy: quaternions as (x, y, z, w), intrinsic ZYX = yaw, pitch, roll
        q = np.column_stack([d[f"{p}[{k}]"] for k in (1, 2, 3, 0)])
        return Rotation.from_quat(q).as_euler("ZYX")[:, ::-1]

    t = uf.seconds(ulog, att)
    t_sp = uf.seconds(ulog, sp, "timestamp")
    armed = uf.state(ulog, "vehicle_status", "arming_state", t) == uf.ARMED
    keep = armed & (t >= t_sp[0]) & (t <= t_sp[-1])
    e_sp = euler(sp, "q_d")
    ref = np.column_stack([np.interp(t[keep], t_sp, np.unwrap(e_sp[:, k])) for k in range(3)])
    err = np.degrees(np.abs((euler(att, "q")[keep] - ref + np.pi) % (2 * np.pi) - np.pi))
    got = analyze(EVENTS).result["setpoint_tracking"]["attitude"]
    for k, axis in enumerate(("roll", "pitch", "yaw")):
        assert got[axis]["rms_deg"] == pytest.approx(np.sqrt(np.mean(err[:, k] ** 2)),
                                                     rel=1e-6, abs=1e-9)
        assert got[axis]["max_deg"] == pytest.approx(np.max(err[:, k]), rel=1e-6)


def test_the_duration_is_the_logs_as_flight_review_shows_it(tmp_path):
    """One message stamped long after the others (a topic published once, late): the
    headline duration is the log's, its last stamp less its header's, as pyulog counts it
    for Flight Review; the span of the telemetry is a figure of its own."""
    spec = flight("v1.14")
    late_us = spec.start_us + 1_174_058_246
    spec.topics.append(Topic("parameter_update", "uint64_t timestamp;uint32_t instance;",
                             {"timestamp": np.array([late_us], np.uint64)}))
    path = write_ulog(tmp_path / "late.ulg", spec)
    ulog = ULog(str(path))
    r = analyze(path).result
    assert r["duration_s"] == pytest.approx(
        (ulog.last_timestamp - ulog.start_timestamp) * 1e-6, abs=1e-6)
    assert r["duration_s"] == pytest.approx(1174.058246, abs=1e-6)
    assert r["flight"]["log_duration_s"] == r["duration_s"]
    ends = [uf.seconds(ulog, uf.topic(ulog, name)) for name in ("vehicle_local_position",
                                                          "vehicle_attitude")]
    span = max(t.max() for t in ends) - min(t.min() for t in ends)
    assert r["data_span_s"] == pytest.approx(span, abs=1e-9) and span < 41.0


def test_a_ulogs_analysis_never_loads_pymavlink(tmp_path):
    """A ULog is not MAVLink: its analysis, figures and plots included, leaves pymavlink
    out of the process (its ``common`` dialect alone is about 10 MB resident, a third of
    a 30 MB log's 3x budget)."""
    code = ("import sys\nfrom tools.cli import main\n"
            f"assert main(['analyze', {str(EVENTS)!r}, '--json', '--plots', "
            f"{str(tmp_path / 'plots')!r}]) == 0\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'pymavlink'))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "[]"
    pngs = sorted((tmp_path / "plots").glob("*.png"))
    assert pngs, "no figure written"
    for png in pngs:
        png_ok(png)


def test_a_ulog_with_no_data_messages_is_one_line_and_exit_2(tmp_path):
    """The 16-byte header only; the header and the definitions (formats, info); those and
    the subscriptions, without a data message: nothing was logged, and the analysis says
    so in one line and exits 2, as for an empty file."""
    data = write_ulog(tmp_path / "full.ulg", flight("v1.14")).read_bytes()
    kinds = records(data)
    first = {chr(kind): next(at for at, _, k in kinds if k == kind)
             for kind in (ord("A"), ord("D"))}
    for name, size in (("header", 16), ("definitions", first["A"]),
                       ("subscriptions", first["D"])):
        path = tmp_path / f"{name}.ulg"
        path.write_bytes(data[:size])
        with pytest.raises(LogFileError, match="a ULog with no data messages") as refused:
            analyze(path)
        assert "\n" not in str(refused.value), name
    proc = _cli(str(tmp_path / "subscriptions.ulg"), "--json")
    assert proc.returncode == 2 and proc.stdout == "", proc.stderr
    assert proc.stderr.startswith("mintime analyze: error: ") and \
        "a ULog with no data messages" in proc.stderr, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("share", [0.1, 0.5, 0.9])
def test_a_cut_ulog_is_analysed_as_far_as_it_goes(tmp_path, share):
    data = EVENTS.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[:int(len(data) * share)])
    proc = _cli(str(cut), "--json")
    assert proc.returncode == 0, proc.stderr
    assert "partial log" in proc.stderr and "Traceback" not in proc.stderr
    r = json.loads(proc.stdout)
    assert r["complete"] is False and "ends inside a ULog message" in r["stopped_at"]
    assert 0.99 < r["recovered_fraction"] < 1.0  # the share of the file that was whole
    # what was recovered is exactly what pyulog reads of the cut file
    lp = uf.topic(ULog(str(cut)), "vehicle_local_position")
    assert r["flight"]["max_speed_up_m_s"] == pytest.approx(np.max(-lp["vz"]), rel=1e-6)
    full = analyze(EVENTS).result
    assert r["messages"] < full["messages"]
    assert r["duration_s"] == pytest.approx(share * full["duration_s"], abs=0.2 * full[
        "duration_s"])


@pytest.mark.slow
def test_a_ulog_missing_topics_names_them_and_computes_the_rest(tmp_path):
    ulog = ULog(str(EVENTS))
    ulog.data_list[:] = [d for d in ulog.data_list if d.name not in (
        "vehicle_local_position", "trajectory_setpoint", "vehicle_status")]
    path = tmp_path / "stripped.ulg"
    ulog.write_ulog(str(path))
    proc = _cli(str(path), "--json")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert "vehicle_local_position" in r["missing"]["estimate"]
    assert "vehicle_status" in r["missing"]["modes"]
    assert r["flight"]["max_tilt_deg"] == pytest.approx(
        analyze(EVENTS).result["flight"]["max_tilt_deg"])   # the attitude is still there
    assert r["flight"]["distance_m"] is None and r["tracking_rms_m"] is None


@pytest.mark.slow
def test_the_reader_is_picked_by_content_and_every_output_is_written(tmp_path):
    disguised = tmp_path / "px4.mcap"  # a ULog under the wrong extension
    disguised.write_bytes(EVENTS.read_bytes())
    out = tmp_path / "out"
    proc = _cli(str(disguised), "--plots", str(out / "plots"), "--csv", str(out / "csv"),
                "--report", str(out / "report.html"))
    assert proc.returncode == 0, proc.stderr
    assert "log format                   ulog" in proc.stdout
    assert "against the setpoints (trajectory_setpoint" in proc.stdout
    assert {"path.png", "setpoints.png", "attitude.png"} <= {
        p.name for p in (out / "plots").iterdir()}
    header = (out / "csv" / "vehicle_local_position_0.csv").read_text().splitlines()[0]
    assert header.startswith("timestamp,") and ",vx," in header
    html = (out / "report.html").read_text()
    assert "<h3>Tracking against the vehicle's setpoints</h3>" in html and "AUTO_RTL" in html
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"ULog\x01\x12\x35\x01" + b"\x00" * 3)  # a header and nothing else
    for path, needle in ((junk, "header or definitions cannot be read"),
                         (tmp_path / "random.ulg", "not a flight log")):
        if not path.exists():
            path.write_bytes(bytes(range(256)) * 4)
        proc = _cli(str(path))
        assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
        assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1


@pytest.mark.slow
def test_ours_and_a_px4_log_side_by_side(lockstep_log, tmp_path):
    proc = _cli(str(lockstep_log), str(EVENTS), "--json", "--plots", str(tmp_path / "p"),
                "--report", str(tmp_path / "report.html"))
    assert proc.returncode == 0, proc.stderr
    ours, px4 = json.loads(proc.stdout)
    assert (ours["format"], px4["format"]) == ("mcap", "ulog")
    assert ours["tracking_against"] == "plan (truth)"
    assert px4["tracking_against"] == "trajectory_setpoint (estimate)"
    assert {"compare_path.png", "compare_tracking.png"} <= {
        p.name for p in (tmp_path / "p").iterdir()}
    text = _cli(str(lockstep_log), str(EVENTS)).stdout
    row = next(line for line in text.splitlines() if line.startswith("tracking against"))
    assert "plan (truth)" in row and "trajectory_setpoint (estimate)" in row
    html = (tmp_path / "report.html").read_text()
    assert html.count("<h3>Flight</h3>") == 2 and "sample_px4_events.ulg" in html


@needs_chromium
def test_a_ulog_report_renders_in_headless_chromium(tmp_path):
    browser = chromium()
    assert browser, "MINTIME_REQUIRE_BROWSER is set but no Chromium is installed"
    report = tmp_path / "report.html"
    assert _cli(str(EVENTS), "--report", str(report)).returncode == 0
    _, stderr, shot = render(browser, report, tmp_path)
    assert console_errors(stderr) == [], stderr[-2000:]
    png_ok(shot)
