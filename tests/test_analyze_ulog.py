"""`mintime analyze` on real PX4 logs (ULog), checked against an independent computation
with pyulog and numpy: the flight summary, the tracking against the vehicle's own
setpoints, the estimate against SITL ground truth; cut, damaged and incomplete logs.

The logs are PX4's own test logs (pyulog's test set, ``../shared/data/ulog/`` beside the
repository), read where they stand.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from browser import chromium, console_errors, needs_chromium, png_ok, render
from pyulog import ULog
from scipy.spatial.transform import Rotation

from tools.analysis.summary import analyze

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "ulog"
EVENTS = DATA / "sample_px4_events.ulg"           # SITL: takeoff, hold, RTL, land
TRUTH = DATA / "sample_logging_tagged_and_default_params.ulg"  # SITL with ground truth

pytestmark = pytest.mark.skipif(not EVENTS.exists() or not TRUTH.exists(),
                                reason=f"PX4's sample ULogs are not at {DATA}")

#: nav_states counted for position tracking, written out here independently
POSITION_NAV = {2, 3, 4, 5, 6, 14, 17, 18, 19, 20, 21, 22}


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", "analyze", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _topic(ulog: ULog, name: str) -> dict:
    return ulog.get_dataset(name).data


def _previous(t_change: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The value last set at or before each t (what a state topic says at that time)."""
    i = np.searchsorted(t_change, t, side="right") - 1
    return np.where(i >= 0, values[np.clip(i, 0, None)], values[0])


def test_flight_summary_is_what_pyulog_reads():
    ulog = ULog(str(EVENTS))
    t0 = ulog.start_timestamp
    lp = _topic(ulog, "vehicle_local_position")
    vs = _topic(ulog, "vehicle_status")
    att = _topic(ulog, "vehicle_attitude")
    r = analyze(EVENTS).result
    f = r["flight"]
    assert r["format"] == "ulog" and r["complete"] is True
    assert f["max_speed_horizontal_m_s"] == pytest.approx(
        np.max(np.hypot(lp["vx"], lp["vy"])), rel=1e-6)
    assert f["max_speed_up_m_s"] == pytest.approx(np.max(-lp["vz"]), rel=1e-6)
    assert f["max_speed_down_m_s"] == pytest.approx(np.max(lp["vz"]), rel=1e-6)
    xyz = np.column_stack([lp["x"], lp["y"], lp["z"]]).astype(float)
    assert f["distance_m"] == pytest.approx(np.sum(np.linalg.norm(np.diff(xyz, axis=0),
                                                                  axis=1)), rel=1e-6)
    # tilt from the quaternion directly: the body z axis against the vertical
    qx, qy = att["q[1]"].astype(float), att["q[2]"].astype(float)
    assert f["max_tilt_deg"] == pytest.approx(
        np.degrees(np.max(np.arccos(1 - 2 * (qx * qx + qy * qy)))), abs=1e-3)
    armed = [(t, s) for t, s in vs_changes(vs, "arming_state")]
    on = [t for t, s in armed if s == 2]
    off = [t for t, s in armed if s != 2 and t > on[0]]
    assert f["flight_time_s"] == pytest.approx((off[0] - on[0]) * 1e-6, abs=1e-6)
    assert [m["mode"] for m in f["modes"]] == ["AUTO_LOITER", "AUTO_TAKEOFF", "AUTO_LOITER",
                                              "AUTO_RTL", "AUTO_LOITER"]
    assert f["modes"][1]["from_s"] == pytest.approx((on[0] - t0) * 1e-6)
    assert f["log_duration_s"] == pytest.approx((ulog.last_timestamp - t0) * 1e-6, abs=1e-3)
    assert f["software"].startswith("v1.15.0") and "PX4_SITL" in f["vehicle"]
    texts = [e["text"] for e in r["timeline"]]
    # PX4's events, decoded with the definitions the log carries (nothing downloaded)
    assert any("Takeoff detected" in t for t in texts)
    assert any("RTL: start return" in t for t in texts)
    assert any("GPS fix too low" in w["text"] for w in f["warnings"])
    assert set(r["sources"]) >= {"estimate", "attitude", "position_setpoints",
                                 "attitude_setpoints", "modes", "events"}


def vs_changes(vs: dict, key: str):
    last = None
    for t, v in zip(vs["timestamp"], vs[key], strict=True):
        if v != last:
            yield int(t), int(v)
            last = v


def _counted_mask(ulog: ULog, t_us: np.ndarray) -> np.ndarray:
    """Armed, in a position-controlled nav_state, not landed: the samples PX4 tracks."""
    vs = _topic(ulog, "vehicle_status")
    ld = _topic(ulog, "vehicle_land_detected")
    nav = _previous(vs["timestamp"], vs["nav_state"].astype(int), t_us)
    arm = _previous(vs["timestamp"], vs["arming_state"].astype(int), t_us)
    landed = _previous(ld["timestamp"], ld["landed"].astype(int), t_us)
    return np.isin(nav, list(POSITION_NAV)) & (arm == 2) & (landed == 0)


def test_position_tracking_against_trajectory_setpoint():
    ulog = ULog(str(EVENTS))
    lp = _topic(ulog, "vehicle_local_position")
    sp = _topic(ulog, "trajectory_setpoint")
    t = lp["timestamp_sample"].astype(np.int64)
    keep = _counted_mask(ulog, t) & (t >= sp["timestamp"][0]) & (t <= sp["timestamp"][-1])
    ref = np.column_stack([np.interp(t[keep], sp["timestamp"], sp[f"position[{k}]"])
                           for k in range(3)])
    err = np.column_stack([lp["x"], lp["y"], lp["z"]])[keep] - ref
    h = np.hypot(err[:, 0], err[:, 1])
    ok = np.isfinite(h)
    r = analyze(EVENTS).result
    block = r["setpoint_tracking"]["position"]["estimate"]
    assert r["setpoint_tracking"]["position"]["reference"] == "trajectory_setpoint"
    assert block["horizontal"]["rms_m"] == pytest.approx(np.sqrt(np.mean(h[ok] ** 2)),
                                                         rel=1e-9)
    assert block["horizontal"]["max_m"] == pytest.approx(np.max(h[ok]), rel=1e-9)
    v = np.abs(err[:, 2])
    assert block["vertical"]["max_m"] == pytest.approx(np.nanmax(v), rel=1e-9)
    assert block["samples"] == int(np.isfinite(err).any(axis=1).sum())
    assert r["tracking_against"] == "trajectory_setpoint (estimate)"
    assert r["tracking_rms_m"] == block["horizontal"]["rms_m"]
    assert r["missing"]["truth"].startswith("no vehicle_local_position_groundtruth")


def test_attitude_tracking_against_the_attitude_setpoint():
    ulog = ULog(str(EVENTS))
    att = _topic(ulog, "vehicle_attitude")
    sp = _topic(ulog, "vehicle_attitude_setpoint")
    vs = _topic(ulog, "vehicle_status")

    def euler(d, p):  # scipy: quaternions as (x, y, z, w), intrinsic ZYX = yaw, pitch, roll
        q = np.column_stack([d[f"{p}[{k}]"] for k in (1, 2, 3, 0)])
        return Rotation.from_quat(q).as_euler("ZYX")[:, ::-1]

    t = att["timestamp_sample"].astype(np.int64)
    armed = _previous(vs["timestamp"], vs["arming_state"].astype(int), t) == 2
    keep = armed & (t >= sp["timestamp"][0]) & (t <= sp["timestamp"][-1])
    e_sp = euler(sp, "q_d")
    ref = np.column_stack([np.interp(t[keep], sp["timestamp"], np.unwrap(e_sp[:, k]))
                           for k in range(3)])
    err = np.degrees(np.abs((euler(att, "q")[keep] - ref + np.pi) % (2 * np.pi) - np.pi))
    got = analyze(EVENTS).result["setpoint_tracking"]["attitude"]
    for k, axis in enumerate(("roll", "pitch", "yaw")):
        assert got[axis]["rms_deg"] == pytest.approx(np.sqrt(np.mean(err[:, k] ** 2)),
                                                     rel=1e-6, abs=1e-9)
        assert got[axis]["max_deg"] == pytest.approx(np.max(err[:, k]), rel=1e-6)


def test_estimation_against_sitl_ground_truth():
    ulog = ULog(str(TRUTH))
    lp = _topic(ulog, "vehicle_local_position")
    gt = _topic(ulog, "vehicle_local_position_groundtruth")
    # the two frames' origins: ground truth's N/E onto the estimate's (1e-7 deg apart here)
    lat_e, lon_e = lp["ref_lat"][-1], lp["ref_lon"][-1]
    dn = np.radians(gt["ref_lat"][-1] - lat_e) * 6371000.0
    de = np.radians(gt["ref_lon"][-1] - lon_e) * 6371000.0 * np.cos(np.radians(lat_e))
    tg = gt["timestamp"].astype(np.int64)  # its timestamp_sample is not filled in (0)
    t = lp["timestamp_sample"].astype(np.int64)
    keep = (t >= tg[0]) & (t <= tg[-1])
    truth = np.column_stack([np.interp(t[keep], tg, gt["x"]) + dn,
                             np.interp(t[keep], tg, gt["y"]) + de,
                             np.interp(t[keep], tg, gt["z"])])
    err = np.column_stack([lp["x"], lp["y"], lp["z"]])[keep] - truth
    r = analyze(TRUTH).result
    assert r["estimation_rms_m"] == pytest.approx(
        np.sqrt(np.mean(np.sum(err * err, axis=1))), rel=1e-4)
    assert r["estimation"]["position"]["n"]["max_m"] == pytest.approx(
        np.max(np.abs(err[:, 0])), rel=1e-4)
    assert "vehicle_local_position_groundtruth" in r["sources"]["truth"]
    # never armed, no position setpoints: named, and the rest computed
    assert r["flight"]["flight_time_s"] == 0.0
    assert [m["mode"] for m in r["flight"]["modes"]] == ["MANUAL"]
    assert "trajectory_setpoint" in r["missing"]["position_setpoints"]
    assert r["tracking_rms_m"] is None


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
    lp = _topic(ULog(str(cut)), "vehicle_local_position")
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
