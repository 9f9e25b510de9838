"""`mintime analyze` on a flight flown on real PX4 SITL: our MCAP and PX4's own ULog of one
short replanned flight (``tests/data/px4_sitl/``, its README says how they were made),
checked against independent computations with mcap + numpy and pyulog + numpy: the
MCAP's timeline, flight time and setpoint tracking (against PX4's own record of the same
flight), the ULog's tracking and estimation against SIH's ground truth, optional fields
missing, and the side by side agreeing with PX4's figure within 5 cm.

Every time here is PX4's clock (s since its boot): our MCAP's publish_time and
``time_boot_ms``, the ULog's ``timestamp``; no wall-clock time is asserted.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import ulog_figures as uf
from mcap.reader import make_reader
from pyulog import ULog

from tools.analysis import summary
from tools.analysis.summary import analyze, lend_plan_window

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "px4_sitl"
MCAP, ULOG = DATA / "flight.mcap", DATA / "px4.ulg"

#: the side by side must agree on the setpoint tracking within this (m, RMS)
AGREE_M = 0.05
#: PX4's nav_state numbers (vehicle_status.msg) and their HEARTBEAT names
NAV_NAMES = {4: "HOLD", 14: "OFFBOARD", 18: "LAND"}


# -- the logs, read here without the analysis ---------------------------------------------

@pytest.fixture(scope="module")
def channels() -> dict[str, list[tuple[float, dict]]]:
    """topic -> [(publish_time s, payload)] of our MCAP, in file order."""
    out: dict[str, list] = {}
    with open(MCAP, "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append((msg.publish_time * 1e-9,
                                                      json.loads(msg.data)))
    return out


@pytest.fixture(scope="module")
def ulog() -> ULog:
    return ULog(str(ULOG))


@pytest.fixture(scope="module")
def ours():
    return analyze(MCAP)


@pytest.fixture(scope="module")
def px4():
    return analyze(ULOG)


@pytest.fixture(scope="module")
def side_by_side():
    """What ``mintime analyze flight.mcap px4.ulg`` computes (cli.run)."""
    analyses = [analyze(MCAP), analyze(ULOG)]
    lend_plan_window(analyses, [MCAP.name, ULOG.name])
    return [a.result for a in analyses]


def _offboard_in_air(ulog: ULog, t: np.ndarray) -> np.ndarray:
    """PX4's own record: armed in OFFBOARD and not landed, at PX4 times t (s)."""
    return uf.counted(ulog, t, uf.OFFBOARD_NAV)


def _sorted(t: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(t, kind="stable")
    return t[order], values[order]


def _mcap_series(channels, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """(time_boot_ms as s, x y z) of a MAVLink channel of our MCAP, in time order."""
    rows = [d for _, d in channels[topic]]
    return _sorted(np.array([d["time_boot_ms"] for d in rows]) / 1e3,
                   np.array([[d["x"], d["y"], d["z"]] for d in rows], float))


def _plan_window(channels) -> tuple[float, float]:
    """The plan's t = 0 (/plan/execution) to the end of its newest version spliced in."""
    t0 = channels["/plan/execution"][-1][1]["t0_vehicle_s"]
    newest = max(channels["/plan/versions"], key=lambda r: r[1]["version"])[1]
    return t0, newest["t0_vehicle_s"] + newest["duration_s"]


# -- our MCAP -------------------------------------------------------------------------------

def test_the_mcaps_mode_timeline_and_flight_time_are_px4s(ours, ulog, channels):
    """Our log sees PX4's modes in its 1 Hz heartbeat; each change is timed by the
    accepted COMMAND_ACK of the command that asked for it, and arming by PX4's own event:
    the timeline is PX4's (vehicle_status in its ULog) to a few milliseconds, and so is
    the flight time armed."""
    f = ours.result["flight"]
    px4 = [(t, NAV_NAMES[nav], armed) for t, nav, armed in uf.changes(ulog)]
    # a state PX4 left within a heartbeat (armed in HOLD for 24 ms, then OFFBOARD) is not
    # one our log can show
    seen = [c for c, nxt in zip(px4, px4[1:] + [(np.inf, "", False)], strict=True)
            if nxt[0] - c[0] > 0.1]
    modes = f["modes"]
    assert [(m["mode"], m["armed"]) for m in modes] == [(m, a) for _, m, a in seen]
    for m, (t, _, _) in zip(modes[1:], seen[1:], strict=True):   # the first: the log's start
        assert m["from_s"] == pytest.approx(t, abs=0.03), m
    armed = [(t, a) for t, _, a in uf.changes(ulog)]
    on = next(t for t, a in armed if a)
    off = next(t for t, a in armed if not a and t > on)
    assert f["flight_time_s"] == pytest.approx(off - on, abs=0.03)
    # ... and exactly the span between PX4's "Armed by" and "Disarmed by" events
    said = {d["message"].split(" by ")[0]: t for t, d in channels["/vehicle/events"]
            if d["message"].startswith(("Armed by", "Disarmed by"))}
    assert f["flight_time_s"] == pytest.approx(said["Disarmed"] - said["Armed"], abs=1e-9)
    assert "COMMAND_ACK" in ours.result["sources"]["modes"]


def test_the_mcaps_warnings_are_on_the_vehicle_clock(ours, channels):
    """Each warning of the summary is a record of the log at its publish time (PX4's
    clock), and the timeline counts plan time from /plan/execution's t = 0."""
    records = {(round(t, 6), d["message"]) for topic in ("/bridge/events", "/vehicle/events")
               for t, d in channels[topic]}
    warnings = ours.result["flight"]["warnings"]
    assert warnings and any(w["text"].startswith("bridge: tracking error") for w in warnings)
    for w in warnings:
        assert (round(w["t_s"], 6), w["text"].split(": ", 1)[1]) in records, w
    t0 = channels["/plan/execution"][-1][1]["t0_vehicle_s"]
    for e in ours.result["timeline"]:
        assert e["plan_t_s"] == pytest.approx(e["t_s"] - t0, abs=1e-9)
    # the bridge's warning names the plan time of the worst error since the last one;
    # it is written when due, at or after that time
    tracking = next(e for e in ours.result["timeline"] if "tracking error" in e["text"])
    named = float(tracking["text"].split("(plan time ")[1].split(" s)")[0])
    assert tracking["plan_t_s"] >= named - 0.05


def test_the_mcaps_setpoint_tracking_is_numpys_in_px4s_window(ours, ulog, channels):
    """The estimate (LOCAL_POSITION_NED) against the setpoints sent
    (SET_POSITION_TARGET_LOCAL_NED), both at time_boot_ms: counted in OFFBOARD in the
    air, in PX4's own record of when that was (its ULog), the same samples and figures;
    and within the plan window the same again."""
    t, pos = _mcap_series(channels, "/mavlink/in/LOCAL_POSITION_NED")
    t_sp, sp = _mcap_series(channels, "/mavlink/out/SET_POSITION_TARGET_LOCAL_NED")
    r = ours.result
    st = r["setpoint_tracking"]
    assert st["position"]["counted"] == "armed in OFFBOARD, in the air"
    t0, t1 = _plan_window(channels)
    in_air = _offboard_in_air(ulog, t)
    for key, keep in (("offboard", in_air), ("plan", in_air & (t >= t0) & (t <= t1))):
        want = uf.tracking(t, pos, t_sp, sp, keep)
        got = st[key]["estimate"]
        assert got["samples"] == want["n"], key
        assert got["horizontal"]["rms_m"] == pytest.approx(want["h"], rel=1e-9), key
        assert got["vertical"]["rms_m"] == pytest.approx(want["v"], rel=1e-9), key
        assert got["horizontal"]["max_m"] == pytest.approx(want["max"], rel=1e-9), key
    assert st["position"]["estimate"] == st["offboard"]["estimate"]  # sent: flown in OFFBOARD
    assert r["setpoint_tracking_rms_m"] == st["plan"]["estimate"]["horizontal"]["rms_m"]
    assert r["setpoint_tracking_window"].startswith("plan, OFFBOARD ")


def test_a_replanned_px4_flight_is_compared_with_the_setpoints_it_flew(ours, channels):
    """Replanned in flight, without a truth from PX4 (no SIM_STATE): the headline tracking
    is the estimate against the setpoints the flight was sent over the plan window (to the
    end of its newest version), not against the first plan."""
    r = ours.result
    assert r["replans"] > 10 and r["replanning"]["accepted"] > 10
    assert "SIM_STATE" in r["missing"]["truth"]
    assert r["tracking_against"] == "setpoints, replanned (estimate)"
    t, pos = _mcap_series(channels, "/mavlink/in/LOCAL_POSITION_NED")
    t_sp, sp = _mcap_series(channels, "/mavlink/out/SET_POSITION_TARGET_LOCAL_NED")
    t0, t1 = _plan_window(channels)
    want = uf.tracking(t, pos, t_sp, sp, (t >= t0) & (t <= t1))
    assert r["estimate_tracking_rms_m"] == pytest.approx(want["h"], rel=1e-9)
    assert r["tracking_rms_m"] == r["estimate_tracking_rms_m"]
    assert r["vertical_rms_m"] == pytest.approx(want["v"], rel=1e-9)
    assert r["tracking_max_m"] == pytest.approx(want["max"], rel=1e-9)
    # the first plan is not what was flown: the versions spliced in moved the reference
    # (decimetres), and the estimate against it is another figure
    fd = ours.data
    keep = (t >= t0) & (t <= t1)
    _, first = fd.reference(t[keep])
    assert np.max(np.linalg.norm(uf.interpolate(t[keep], t_sp, sp) - first, axis=1)) > 0.3
    h = np.hypot(*(pos[keep, :2] - first[:, :2]).T)
    assert abs(np.sqrt(np.mean(h * h)) - r["estimate_tracking_rms_m"]) > 0.1


# -- PX4's ULog ------------------------------------------------------------------------------

def test_the_ulog_is_read_on_px4s_clock_with_sih_ground_truth(px4, ulog):
    """The ULog's times are its own stamps (s since PX4's boot, the clock of our MCAP);
    its tracking against trajectory_setpoint and its estimation error are against SIH's
    ground truth (vehicle_local_position_groundtruth), as pyulog and numpy compute them."""
    r = px4.result
    changes = uf.changes(ulog)
    offboard = next(t for t, nav, _ in changes if nav in uf.OFFBOARD_NAV)
    assert any(m["mode"] == "OFFBOARD" and m["from_s"] == pytest.approx(offboard, abs=1e-9)
               for m in r["flight"]["modes"])
    t_sp, sp = uf.setpoints(ulog)                 # trajectory_setpoint's position[3]
    # the truth's frame onto the estimate's: PX4's origins (ref_lat/lon) differ a little
    st = r["setpoint_tracking"]
    for name, (t, pos) in (("estimate", uf.estimate(ulog)), ("truth", uf.truth(ulog))):
        want = uf.tracking(t, pos, t_sp, sp, _offboard_in_air(ulog, t))
        got = st["offboard"][name]
        assert got["samples"] == want["n"], name
        assert got["horizontal"]["rms_m"] == pytest.approx(want["h"], rel=1e-6), name
        assert got["vertical"]["rms_m"] == pytest.approx(want["v"], rel=1e-6), name
    assert "vehicle_local_position_groundtruth" in st["offboard"]["truth"]["source"]
    assert r["tracking_against"] == "trajectory_setpoint (truth)"
    # the estimate against the truth, over the whole log (no plan here)
    err = uf.estimation_error(ulog)
    assert r["estimation_rms_m"] == pytest.approx(np.sqrt(np.mean(np.sum(err * err, axis=1))),
                                                  rel=1e-6)
    assert r["estimation"]["position"]["d"]["max_m"] == pytest.approx(np.max(np.abs(err[:, 2])),
                                                                      rel=1e-6)


def test_a_condition_the_mode_does_not_need_is_no_failsafe(px4, ulog):
    """The offboard signal is lost once the bridge stops streaming in HOLD: PX4 sets the
    flag, but HOLD does not need it (mode_req_offboard_signal), and PX4 took no action."""
    ff = uf.topic(ulog, "failsafe_flags")
    rises = np.flatnonzero(np.diff(ff["offboard_control_signal_lost"].astype(int)) > 0) + 1
    assert len(rises)   # the flight this test is about
    nav = uf.previous(uf.topic(ulog, "vehicle_status")["timestamp"] * 1e-6,
                    uf.topic(ulog, "vehicle_status")["nav_state"].astype(int),
                    ff["timestamp"][rises] * 1e-6)
    assert all(int(ff["mode_req_offboard_signal"][k]) >> int(n) & 1 == 0
               for k, n in zip(rises, nav, strict=True))
    r = px4.result
    assert r["flight"]["failsafes"] == []
    assert any(e["kind"] == "info" and "offboard_control_signal_lost set, not needed in "
               "AUTO_LOITER" in e["text"] for e in r["timeline"])


def test_optional_ulog_fields_missing_drop_only_their_figures(monkeypatch):
    """A ULog whose topics lack fields (another PX4 version, a custom logger list): the
    figures made from them are not computed, and named; the rest are."""
    from tools.analysis.ulog_flight import load_ulog_flight
    from tools.analysis.ulog_reader import read_ulog

    full = analyze(ULOG).result
    ulog, log = read_ulog(ULOG)
    for d in ulog.data_list:
        if d.name == "vehicle_local_position":
            for k in ("eph", "epv", "evh", "evv", "vx", "vy", "vz"):
                del d.data[k]
        elif d.name == "vehicle_local_position_groundtruth":
            for k in ("x", "y", "z", "vx", "vy", "vz"):
                del d.data[k]
        elif d.name == "trajectory_setpoint":
            del d.data["yaw"]
        elif d.name == "failsafe_flags":
            del d.data["mode_req_offboard_signal"]
    fd = load_ulog_flight(ulog, log)
    monkeypatch.setattr(summary, "read_flight", lambda _path: fd)
    r = analyze(ULOG).result
    assert "vx" in r["missing"]["vehicle_local_position fields"]
    assert "no position" in r["missing"]["truth"]
    assert r["flight"]["max_speed_horizontal_m_s"] is None          # no velocity
    assert r["estimation_rms_m"] is None and r["estimation_inside_2sigma"] is None
    # what does not need them is still computed, to the same figures
    assert r["flight"]["distance_m"] == pytest.approx(full["flight"]["distance_m"])
    assert r["flight"]["flight_time_s"] == pytest.approx(full["flight"]["flight_time_s"])
    assert r["setpoint_tracking"]["offboard"]["estimate"] == \
        full["setpoint_tracking"]["offboard"]["estimate"]
    # without the mode requirement, the flag is reported as PX4 set it
    assert any(f["text"].endswith("offboard_control_signal_lost")
               for f in r["flight"]["failsafes"])

    ulog, log = read_ulog(ULOG)
    for d in ulog.data_list:
        if d.name == "vehicle_status":
            del d.data["arming_state"]
    fd = load_ulog_flight(ulog, log)
    r = analyze(ULOG).result
    assert "arming_state" in r["missing"]["modes"]
    assert r["flight"]["flight_time_s"] is None and r["flight"]["modes"] == []
    assert r["setpoint_tracking"]["position"]["estimate"]["samples"] > 0


# -- side by side -----------------------------------------------------------------------------

def test_side_by_side_ours_and_px4s_agree_on_the_setpoint_tracking(side_by_side, channels):
    """`mintime analyze flight.mcap px4.ulg`: both count the estimate against the
    setpoints in OFFBOARD while the plan is flown (the ULog is lent our plan window: one
    flight, one clock), and agree within 5 cm; over all of OFFBOARD too."""
    mcap, ulg = side_by_side
    t0, t1 = _plan_window(channels)
    assert ulg["setpoint_tracking"]["plan"]["window_s"] == pytest.approx([t0, t1])
    assert ulg["setpoint_tracking"]["plan"]["same_flight"]["estimates_apart_median_m"] < 0.01
    for r in side_by_side:
        assert r["setpoint_tracking_window"].startswith("plan, OFFBOARD ")
    for key in ("setpoint_tracking_rms_m", "setpoint_tracking_vertical_rms_m",
                "setpoint_tracking_max_m"):
        assert abs(mcap[key] - ulg[key]) < AGREE_M, key
    for key in ("plan", "offboard"):
        a, b = (r["setpoint_tracking"][key]["estimate"] for r in side_by_side)
        for axis in ("horizontal", "vertical"):
            assert abs(a[axis]["rms_m"] - b[axis]["rms_m"]) < AGREE_M, (key, axis)
    # the same figures as each log alone, but for the lent window
    alone = analyze(ULOG).result
    assert "plan" not in alone["setpoint_tracking"]
    assert alone["setpoint_tracking"]["offboard"] == ulg["setpoint_tracking"]["offboard"]


def test_side_by_side_in_the_terminal():
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "analyze", str(MCAP), str(ULOG)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = {line[:30].strip(): line[30:].split() for line in proc.stdout.splitlines()}
    assert rows["estimate vs setpoints in"].count("OFFBOARD") == 2
    for label in ("RMS (horizontal)", "RMS (vertical)"):
        ours, px4 = (float(x) for x in rows[label][::2])   # "90.79 cm 91.07 cm"
        assert abs(ours - px4) < AGREE_M * 100, label
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_the_comparison_plot_of_the_setpoint_tracking(tmp_path):
    from tools.analysis.plots import write_comparison_plots

    datas = [analyze(MCAP).data, analyze(ULOG).data]
    written = write_comparison_plots(datas, ["ours", "px4"], tmp_path)
    assert tmp_path / "compare_setpoints.png" in written
    assert all(p.stat().st_size > 10_000 for p in written)


def test_a_log_of_another_flight_is_not_lent_our_plan_window():
    """Side by side with a ULog of another flight whose clock spans our plan window (PX4's
    sample log, counted from its start: 0-31 s), nothing is lent: its estimate is metres
    from ours there."""
    other = ROOT / "tests" / "data" / "ulog" / "sample_px4_events.ulg"
    analyses = [analyze(MCAP), analyze(other)]
    t0, t1 = analyses[0].data.plan_window
    est = analyses[1].data.estimate
    assert est.t_s[0] < t0 and t1 < est.t_s[-1]   # the clocks overlap
    alone = dict(analyses[1].result)
    lend_plan_window(analyses, [MCAP.name, other.name])
    assert "plan" not in analyses[1].result["setpoint_tracking"]
    assert analyses[1].result["setpoint_tracking_window"] == alone["setpoint_tracking_window"]
