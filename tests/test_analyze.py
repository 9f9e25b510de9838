"""`mintime analyze` on real logs: the demo's log, truncated copies of it,
copies without the truth or the reference, files that are not logs; plots, CSV and the
HTML report read back (the report rendered by headless Chromium)."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from browser import chromium, console_errors, needs_chromium, png_ok, render
from log_messages import log_messages
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from planner.trajectory import Trajectory
from tools.analysis.summary import analyze

R_EARTH = 6_371_000.0  # PX4's sphere, which both sides project on (planner/geodetic.py)


def _local_ne(lat0: float, lon0: float, lat: float, lon: float) -> tuple[float, float]:
    """North/east of (lat, lon) from (lat0, lon0) as PX4's azimuthal equidistant map has
    them, computed from what defines it: great-circle distance and initial bearing."""
    p0, p, dl = math.radians(lat0), math.radians(lat), math.radians(lon - lon0)
    a = math.sin((p - p0) / 2) ** 2 + math.cos(p0) * math.cos(p) * math.sin(dl / 2) ** 2
    dist = 2 * R_EARTH * math.asin(math.sqrt(a))
    bearing = math.atan2(math.sin(dl) * math.cos(p),
                         math.cos(p0) * math.sin(p) - math.sin(p0) * math.cos(p) * math.cos(dl))
    return dist * math.cos(bearing), dist * math.sin(bearing)


def _analyze_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", "analyze", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def demo_figures(demo_flight):
    """Figures of the demo's log computed here, independently of tools.analysis."""
    msgs = log_messages(demo_flight.log)
    traj = Trajectory.from_dict(msgs["/plan/trajectory"][0][2])
    ex = msgs["/plan/execution"][0][2]
    t0, (off_n, off_e) = ex["t0_vehicle_s"], ex["offset_ne_m"]
    home = msgs["/mavlink/in/HOME_POSITION"][0][2]
    lat0, lon0 = home["latitude"] * 1e-7, home["longitude"] * 1e-7
    truth = {}
    for _, pub, d in msgs["/mavlink/in/SIM_STATE"]:
        n, e = _local_ne(lat0, lon0, d["lat_int"] * 1e-7, d["lon_int"] * 1e-7)
        truth.setdefault(pub, (n, e, home["altitude"] * 1e-3 - d["alt"]))
    h_err, est_err = [], []
    for stamp, (n, e, _) in truth.items():
        t = stamp / 1e9 - t0
        if 0.0 <= t <= traj.duration_s:
            ref = traj.sample(t).pos_ned_m
            h_err.append(math.hypot(n - ref[0] - off_n, e - ref[1] - off_e))
    for _, pub, d in msgs["/mavlink/in/LOCAL_POSITION_NED"]:
        t = d["time_boot_ms"] / 1000.0 - t0
        if 0.0 <= t <= traj.duration_s and pub in truth:
            est_err.append(math.dist((d["x"], d["y"], d["z"]), truth[pub]))
    sp = [d["time_boot_ms"] / 1000.0 for _, _, d in
          msgs["/mavlink/out/SET_POSITION_TARGET_LOCAL_NED"]
          if t0 <= d["time_boot_ms"] / 1000.0 <= t0 + traj.duration_s]
    return {"tracking_rms_m": math.sqrt(np.mean(np.square(h_err))),
            "tracking_max_m": max(h_err), "estimation_rms_m": math.sqrt(np.mean(
                np.square(est_err))), "setpoint_rate_hz": (len(sp) - 1) / (sp[-1] - sp[0]),
            "planned_time_s": traj.duration_s, "segments": traj.segment_times_s,
            "t0": t0, "duration": traj.duration_s}


@pytest.mark.slow
def test_analyze_and_help_never_load_the_solver(lockstep_log):
    """`mintime analyze` reads missions and trajectories but solves nothing: CasADi (and
    its slow import) stays out, as it does for `mintime --help`."""
    code = ("import sys\nfrom tools.cli import main\n"
            f"assert main(['analyze', {str(lockstep_log)!r}, '--json']) == 0\n"
            "from tools.cli import build_parser\nbuild_parser('')\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'casadi'))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.slow
def test_figures_match_an_independent_computation(demo_flight, demo_figures):
    proc = _analyze_cli(str(demo_flight.log), "--json")
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = json.loads(proc.stdout)
    print({k: r[k] for k in ("duration_s", "tracking_rms_m", "tracking_max_m",
                             "estimation_rms_m", "setpoint_rate_hz", "recovered_fraction")})
    for key in ("tracking_rms_m", "tracking_max_m", "estimation_rms_m", "setpoint_rate_hz",
                "planned_time_s"):
        assert r[key] == pytest.approx(demo_figures[key], rel=1e-6), key
    # What the demo printed is this analysis of its own log, to the last digit.
    from tools.demo import SUMMARY_KEYS

    printed = demo_flight.summary
    assert {k: printed[k] for k in SUMMARY_KEYS} == {k: r[k] for k in SUMMARY_KEYS}
    for key in ("tracking_rms_m", "tracking_max_m", "estimation_rms_m", "setpoint_rate_hz"):
        assert isinstance(printed[key], float) and printed[key] == r[key], key
    assert r["recovered_fraction"] == 1.0 and r["complete"] is True
    assert r["duration_s"] > r["planned_time_s"]
    assert r["flown_time_s"] == pytest.approx(r["planned_time_s"], abs=0.1)
    segs = r["segments"]
    assert [s["planned_s"] for s in segs] == pytest.approx(demo_figures["segments"])
    assert all(s["miss_m"] < 0.15 and s["reached"] for s in segs)
    # The arrivals lag the plan by the tracking lag (~0.2 s), never by the hold after it.
    assert sum(s["flown_s"] for s in segs) == pytest.approx(r["planned_time_s"], abs=0.5)
    assert segs[-1]["arrival_s"] <= r["planned_time_s"] + 0.5
    # The link: clean loopback, (next to) nothing lost; setpoints every 20 ms of vehicle time.
    assert r["link_loss_fraction"] < 0.005
    assert r["link"]["setpoints"]["nominal_hz"] == 50.0
    assert r["link"]["telemetry"]["LOCAL_POSITION_NED"]["rate_hz"] == pytest.approx(30.0,
                                                                                   abs=1.5)
    # Every limit of Table I that a 2D plan has is checked; violations are the failed ones.
    checked = {c["limit"] for c in r["constraints"]}
    assert checked == {"speed_max_m_s", "heading_rate_max_deg_s", "accel_max_m_s2"}
    assert r["violations"] == [c for c in r["constraints"] if c["violated"]]
    for c in r["constraints"]:
        assert c["worst"] is not None and 0.0 <= c["at_s"] <= r["planned_time_s"]
        # the plan itself, measured the same way at the same times, keeps its bounds: what
        # the flight adds past them is its tracking, and the text says so, not VIOLATED
        assert not c["plan_violated"] and c["plan_worst"] <= c["bound"] * 1.01, c
    text = _analyze_cli(str(demo_flight.log)).stdout
    assert "VIOLATED" not in text and "THE PLAN IS PAST ITS BOUND" not in text
    for c in r["violations"]:
        assert f"{100 * c['excess'] / c['bound']:.1f} % past" in text
        assert "the vehicle's tracking, the plan is within" in text
    kinds = {e["kind"] for e in r["timeline"]}
    assert {"mode", "command", "info"} <= kinds
    assert any("OFFBOARD, armed" in e["text"] for e in r["timeline"])
    assert r["missing"] == {}


@pytest.mark.slow
@pytest.mark.parametrize("share", [0.02, 0.3, 0.55, 0.8, 0.97])
def test_a_cut_log_is_analysed_as_far_as_it_goes(demo_flight, demo_figures, tmp_path, share):
    data = demo_flight.log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:int(len(data) * share)])
    r = analyze(cut).result
    assert r["complete"] is False and "cut short" in r["stopped_at"]
    # What a streaming reader recovers, independently: the last SIM_STATE stamp it reaches.
    last = _last_stamp(cut, "/mavlink/in/SIM_STATE")
    t0, dur = demo_figures["t0"], demo_figures["duration"]
    expected = 0.0 if last is None else min(1.0, max(0.0, (last - t0) / dur))
    print(share, r["recovered_fraction"], expected, r["messages"])
    assert r["recovered_fraction"] == pytest.approx(expected, abs=0.01)
    if expected == 0.0:
        assert r["tracking_rms_m"] is None
    elif expected > 0.05:
        assert r["tracking_rms_m"] is not None and r["tracking_rms_m"] < 0.1
        assert r["estimation_rms_m"] is not None
    if share == 0.55:  # once through the command line, as a user runs it
        proc = _analyze_cli(str(cut), "--json")
        assert proc.returncode == 0 and "partial log" in proc.stderr
        assert json.loads(proc.stdout)["recovered_fraction"] == r["recovered_fraction"]


def _last_stamp(path: Path, topic: str) -> float | None:
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    ids, last = set(), None
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f).records:
                if isinstance(rec, Channel) and rec.topic == topic:
                    ids.add(rec.id)
                elif isinstance(rec, Message) and rec.channel_id in ids:
                    last = rec.publish_time / 1e9
        except Exception:  # noqa: BLE001 - the cut tail
            pass
    return last


def _copy_without(src: Path, dst: Path, drop: set[str]) -> None:
    """Rewrite a log without some topics (as a log from a real vehicle, or a bare one)."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        w = Writer(g, compression=CompressionType.ZSTD)
        w.start()
        schemas, channels = {}, {}
        for schema, ch, msg in reader.iter_messages(log_time_order=False):
            if ch.topic in drop:
                continue
            if ch.id not in channels:
                if schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(schema.name, schema.encoding,
                                                           schema.data)
                channels[ch.id] = w.register_channel(ch.topic, ch.message_encoding,
                                                     schemas[schema.id])
            w.add_message(channels[ch.id], msg.log_time, msg.data, msg.publish_time)
        w.finish()


@pytest.mark.slow
def test_without_truth_or_reference_it_says_what_it_cannot_compute(lockstep_log, tmp_path):
    no_truth = tmp_path / "no_truth.mcap"
    _copy_without(lockstep_log, no_truth, {"/mavlink/in/SIM_STATE", "/vehicle/truth_pose"})
    proc = _analyze_cli(str(no_truth), "--json")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["estimation_rms_m"] is None and "SIM_STATE" in r["missing"]["truth"]
    assert r["estimate_tracking_rms_m"] < 0.15  # the estimate against the plan still works
    # and is the headline, said so (a flight on PX4 has no SIM_STATE either)
    assert r["tracking_against"] == "plan (estimate)"
    assert r["tracking_rms_m"] == r["estimate_tracking_rms_m"]
    assert r["setpoint_rate_hz"] > 45 and r["segments"][0]["source"] == "estimate"
    assert all(s["flown_s"] is not None for s in r["segments"])

    no_ref = tmp_path / "no_ref.mcap"
    _copy_without(lockstep_log, no_ref, {"/plan/trajectory"})
    proc = _analyze_cli(str(no_ref))
    assert proc.returncode == 0, proc.stderr
    assert "not computed: reference: no /plan/trajectory channel" in proc.stdout
    r = analyze(no_ref).result
    assert r["segments"] == [] and r["constraints"] == []
    # Without a plan, the headline tracking is against the setpoints the log holds: the
    # same figure as the plan tracking of the whole log, up to the plan's hover ends.
    assert r["tracking_against"] == "SET_POSITION_TARGET_LOCAL_NED (truth)"
    full = analyze(lockstep_log).result
    assert r["tracking_max_m"] == pytest.approx(full["tracking_max_m"], rel=0.1, abs=0.01)
    # (and the full log's also counted while the plan is flown)
    assert r["setpoint_tracking"] == {k: v for k, v in full["setpoint_tracking"].items()
                                      if k != "plan"}
    assert r["recovered_fraction"] == 1.0
    assert r["estimation_rms_m"] == pytest.approx(analyze(lockstep_log).result[
        "estimation_rms_m"], rel=0.15)  # over the whole log, not the plan window
    assert r["setpoint_rate_hz"] is not None


@pytest.mark.slow
def test_files_that_are_not_logs_get_a_clear_error(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    text = tmp_path / "notes.mcap"
    text.write_text("this is not a flight log\n")
    magic_only = tmp_path / "magic.mcap"
    magic_only.write_bytes(b"\x89MCAP0\r\n")
    for path, needle in ((empty, "empty"), (text, "not a flight log: neither MCAP"),
                         (tmp_path / "missing.mcap", "cannot read"),
                         (magic_only, "no readable records")):
        proc = _analyze_cli(str(path), timeout=60)
        assert proc.returncode == 2, (path, proc.stdout, proc.stderr)
        assert needle in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.slow
def test_payloads_of_the_wrong_shape_are_reported_not_fatal(tmp_path):
    """A log with our topic names but anything in them (another tool's, a hand-edited
    one): the analysis says what it cannot compute and writes every output."""
    path = tmp_path / "odd.mcap"
    topics = ["/mavlink/in/LOCAL_POSITION_NED", "/mavlink/in/SIM_STATE",
              "/mavlink/in/HOME_POSITION", "/mavlink/in/ODOMETRY", "/mavlink/in/ATTITUDE",
              "/mavlink/in/HEARTBEAT", "/mavlink/out/SET_POSITION_TARGET_LOCAL_NED",
              "/plan/trajectory", "/plan/execution", "/bridge/events",
              "/mavlink/in/STATUSTEXT", "/mavlink/in/COMMAND_ACK"]
    payloads = [b'{"x": "abc", "time_boot_ms": null}', b"[1, 2, 3]", b"not json",
                b'{"lat_int": "q", "alt": {}}', b'{"latitude": 1, "longitude": "b"}',
                b'{"pose_covariance": [1, "a"]}', b'{"t0_vehicle_s": "x"}',
                b'{"format": "mintime.trajectory", "version": 1, "segments": "no"}',
                b'{"message": 5, "level": "high"}', b'{"custom_mode": "x", "_src": 7}',
                b'{"text": null, "severity": "s"}', b'{"time_usec": 1e400}', b"{}",
                b'{"time_boot_ms": 5, "x": 1.0, "y": 2.0, "z": -1.0, "_src": [1, 1]}']
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cids = {t: w.register_channel(t, "json", sid) for t in topics}
        cdr = w.register_channel("/ros/thing", "cdr", sid)
        t = 1
        for _ in range(3):
            for topic in topics:
                for p in payloads:
                    w.add_message(cids[topic], t, p, t)
                    t += 1000
            w.add_message(cdr, t, b"\x00\x01\x02", t)
        w.finish()
    proc = _analyze_cli(str(path), "--json", "--plots", str(tmp_path / "p"), "--csv",
                        str(tmp_path / "c"), "--report", str(tmp_path / "r.html"), timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(proc.stdout)
    assert "reference" in r["missing"] and "plan_start" in r["missing"]
    assert r["tracking_rms_m"] is None and r["complete"] is True
    assert (tmp_path / "r.html").stat().st_size > 0
    assert (tmp_path / "c" / "ros_thing.csv").exists()


@pytest.mark.slow
def test_plots_csv_and_report_are_written(lockstep_log, tmp_path):
    plots, csvs, report = tmp_path / "plots", tmp_path / "csv", tmp_path / "report.html"
    proc = _analyze_cli(str(lockstep_log), "--plots", str(plots), "--csv", str(csvs),
                        "--report", str(report))
    assert proc.returncode == 0, proc.stderr[-2000:]
    names = sorted(p.name for p in plots.glob("*.png"))
    assert names == ["attitude.png", "controls.png", "estimation.png", "heading.png",
                     "link.png", "path.png", "position.png"]
    for p in plots.glob("*.png"):
        png_ok(p)
    msgs = log_messages(lockstep_log)
    with open(csvs / "mavlink_in_SIM_STATE.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(msgs["/mavlink/in/SIM_STATE"])
    assert int(rows[0]["lat_int"]) == msgs["/mavlink/in/SIM_STATE"][0][2]["lat_int"]
    assert int(rows[0]["publish_time_ns"]) == msgs["/mavlink/in/SIM_STATE"][0][1]
    with open(csvs / "mavlink_in_ODOMETRY.csv", newline="") as f:
        head = next(csv.reader(f))
    assert "pose_covariance[20]" in head
    with open(csvs / "tracking.csv", newline="") as f:
        track = list(csv.DictReader(f))
    assert {"plan_time_s", "ref_n_m", "truth_n_m", "est_n_m"} <= set(track[0])
    html = report.read_text()
    assert html.count("data:image/png;base64,") == 7
    assert "src='http" not in html and "href='http" not in html and "<script" not in html
    assert "Segments: planned against flown" in html


@pytest.mark.slow
@needs_chromium
def test_the_report_renders_in_headless_chromium(lockstep_log, tmp_path):
    browser = chromium()
    assert browser, "MINTIME_REQUIRE_BROWSER is set but no Chromium is installed"
    other = tmp_path / "other.mcap"
    data = lockstep_log.read_bytes()
    other.write_bytes(data[:len(data) // 2])  # a comparison with a cut copy
    report = tmp_path / "report.html"
    proc = _analyze_cli(str(lockstep_log), str(other), "--report", str(report))
    assert proc.returncode == 0, proc.stderr[-2000:]
    # The check itself works: a page with a script error is caught.
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><body><script>undefined_function()</script>"
                   "</body></html>")
    _, stderr, _ = render(browser, bad, tmp_path)
    assert console_errors(stderr), stderr[-2000:]
    _, stderr, shot = render(browser, report, tmp_path)
    assert console_errors(stderr) == [], stderr[-2000:]
    w, h = png_ok(shot)
    assert (w, h) == (1200, 3000)


@pytest.mark.slow
def test_two_logs_side_by_side(lockstep_log, tmp_path):
    # Two runs' logs with the same file name, as `mintime demo --out run1/run2` leaves.
    (tmp_path / "run1").mkdir()
    (tmp_path / "run2").mkdir()
    one, two = tmp_path / "run1" / "flight.mcap", tmp_path / "run2" / "flight.mcap"
    shutil.copy(lockstep_log, one)
    shutil.copy(lockstep_log, two)
    proc = _analyze_cli(str(one), str(two), "--json", "--plots", str(tmp_path / "plots"),
                        "--csv", str(tmp_path / "csv"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    a, b = json.loads(proc.stdout)
    assert a["log"] == str(one) and b["log"] == str(two)
    assert a["tracking_rms_m"] == b["tracking_rms_m"]
    for name in ("compare_path.png", "compare_tracking.png", "run1_flight/path.png",
                 "run2_flight/path.png"):
        png_ok(tmp_path / "plots" / name)
    assert (tmp_path / "csv" / "run1_flight" / "tracking.csv").exists()
    assert (tmp_path / "csv" / "run2_flight" / "tracking.csv").exists()
    text = _analyze_cli(str(one), str(two)).stdout
    header = text.splitlines()[0]
    assert str(one) in header and str(two) in header
    assert "tracking RMS (horizontal)" in text


def test_packet_loss_from_sequence_numbers():
    from tools.analysis.metrics import packet_loss

    assert packet_loss(list(range(10))) == (10, 0)
    assert packet_loss([250, 251, 253, 254, 255, 0, 1]) == (7, 1)   # across the wrap
    assert packet_loss([0, 1, 3, 2, 4, 5]) == (6, 0)                # late, not lost
    assert packet_loss([0, 1, 5, 2, 6]) == (5, 2)                   # 3 and 4 lost
    seq = [k % 256 for k in range(2000) if k % 10]                  # every tenth lost
    assert packet_loss(seq) == (1800, 199)
