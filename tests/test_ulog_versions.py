"""`mintime analyze` on ULogs in the shape of each PX4 release since v1.5
(``px4_ulog_shapes``: one flight, each release's topics and field names, written with
pyulog's writer): every release's log is analysed to the figures pyulog and numpy give
(``ulog_figures``), and what a release does not log is named in ``missing`` with the
figures it drops, the rest computed as for a complete log.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import ulog_figures as uf
from px4_ulog_shapes import FORMATS, SIGNAL_LOST_S, flight
from pyulog import ULog
from ulog_writer import write_ulog

from tools.analysis.summary import analyze

#: what each release's log lacks, beyond "reference" (no minimum-time plan in any ULog)
MISSING = {"v1.5": {"vehicle_local_position fields", "truth"}, "v1.8": set(),
           "v1.10": {"truth"}, "v1.12": {"truth"}, "v1.14": {"truth"},
           "v1.16": set()}
#: the releases with SITL ground truth
TRUTH = ("v1.8", "v1.16")


def _analysed(tmp_path, release: str, drop: dict | None = None, name: str = "log"):
    path = write_ulog(tmp_path / f"{name}-{release}.ulg", flight(release, drop))
    return ULog(str(path)), analyze(path).result


@pytest.mark.parametrize("release", list(FORMATS))
def test_each_release_gives_pyulogs_figures(tmp_path, release):
    ulog, r = _analysed(tmp_path, release)
    json.dumps(r, allow_nan=False)
    assert set(r["missing"]) == {"reference"} | MISSING[release]
    f = r["flight"]
    lp = uf.topic(ulog, "vehicle_local_position")
    assert r["duration_s"] == pytest.approx(
        (ulog.last_timestamp - ulog.start_timestamp) * 1e-6, abs=1e-6)
    assert f["max_speed_horizontal_m_s"] == pytest.approx(
        np.max(np.hypot(lp["vx"], lp["vy"])), rel=1e-6)
    assert f["distance_m"] == pytest.approx(
        np.sum(np.linalg.norm(np.diff(uf.xyz(lp), axis=0), axis=1)), rel=1e-6)
    assert f["max_tilt_deg"] == pytest.approx(uf.tilt_deg(ulog), abs=1e-4)
    t_est, est = uf.estimate(ulog)
    assert f["flight_time_s"] == pytest.approx(uf.flight_time_s(ulog, t_est[-1]), abs=1e-6)
    assert [(m["mode"], m["armed"]) for m in f["modes"]] == [
        ("AUTO_LOITER", False), ("AUTO_TAKEOFF", True), ("OFFBOARD", True),
        ("AUTO_LAND", True), ("AUTO_LOITER", False)]
    # the setpoints of the release: vehicle_local_position_setpoint before v1.10
    t_sp, sp = uf.setpoints(ulog)
    block = r["setpoint_tracking"]["position"]
    assert block["reference"] == ("trajectory_setpoint" if uf.has(ulog, "trajectory_setpoint")
                                  else "vehicle_local_position_setpoint")
    series = [("estimate", (t_est, est))] + ([("truth", uf.truth(ulog))]
                                             if release in TRUTH else [])
    for name, (t, pos) in series:
        want = uf.tracking(t, pos, t_sp, sp, uf.counted(ulog, t))
        assert block[name]["samples"] == want["n"], name
        assert block[name]["horizontal"]["rms_m"] == pytest.approx(want["h"], rel=1e-6), name
        assert block[name]["vertical"]["rms_m"] == pytest.approx(want["v"], rel=1e-6), name
        offboard = uf.tracking(t, pos, t_sp, sp, uf.counted(ulog, t, uf.OFFBOARD_NAV))
        assert r["setpoint_tracking"]["offboard"][name]["horizontal"]["rms_m"] == \
            pytest.approx(offboard["h"], rel=1e-6), name
    assert r["setpoint_tracking"]["attitude"]["roll"]["rms_deg"] == pytest.approx(
        np.degrees(0.02), rel=1e-3)     # the setpoint is the attitude + 0.02 rad of roll
    assert ("truth" in block) == (release in TRUTH)
    err = uf.estimation_error(ulog) if release in TRUTH else None
    assert r["estimation_rms_m"] == (None if err is None else pytest.approx(
        np.sqrt(np.mean(np.sum(err * err, axis=1))), rel=1e-6))


def test_before_v1_6_there_is_no_velocity_sigma(tmp_path):
    _, r = _analysed(tmp_path, "v1.5")
    why = r["missing"]["vehicle_local_position fields"]
    assert why.startswith("vehicle_local_position has no evh, evv: not computed: ")
    assert "velocity's 1-sigma" in why and "position's" not in why
    assert r["sources"]["sigma"] == "vehicle_local_position (eph, epv)"
    assert r["sources"]["estimate"] == "vehicle_local_position (at timestamp)"


def test_a_missing_field_drops_only_its_figures(tmp_path):
    """From the v1.16 log (all of them there): each group of fields left out drops what it
    feeds, named in ``missing``; every other figure is the full log's."""
    _, full = _analysed(tmp_path, "v1.16")
    lp = "vehicle_local_position"
    _, r = _analysed(tmp_path, "v1.16", {lp: ("evh", "evv")}, "no-evh")
    vel = r["estimation"]["velocity"]
    assert "inside_2sigma" not in vel["n"] and "inside_2sigma" in r["estimation"][
        "position"]["n"]
    assert r["estimation_inside_2sigma"] == full["estimation_inside_2sigma"]
    assert vel["n"]["rms_m/s"] == full["estimation"]["velocity"]["n"]["rms_m/s"]
    _, r = _analysed(tmp_path, "v1.16", {lp: ("eph", "epv")}, "no-eph")
    assert r["estimation_inside_2sigma"] is None and "eph, epv" in r["missing"][
        f"{lp} fields"]
    assert r["estimation_rms_m"] == full["estimation_rms_m"]
    _, r = _analysed(tmp_path, "v1.16", {lp: ("vx", "vy", "vz")}, "no-vel")
    assert r["flight"]["max_speed_m_s"] is None and "speeds" in r["missing"][f"{lp} fields"]
    assert r["flight"]["distance_m"] == full["flight"]["distance_m"]
    assert r["setpoint_tracking"]["position"] == full["setpoint_tracking"]["position"]
    gt = "vehicle_local_position_groundtruth"
    _, r = _analysed(tmp_path, "v1.16", {gt: ("ref_lat", "ref_lon")}, "no-origin")
    assert "ref_lat" in r["missing"]["truth origin"]
    assert "origin moved" not in r["sources"]["truth"] and "origin moved" in full[
        "sources"]["truth"]
    assert r["setpoint_tracking"]["position"]["estimate"] == \
        full["setpoint_tracking"]["position"]["estimate"]


def test_without_the_landed_state_tracking_counts_the_ground(tmp_path):
    ulog, full = _analysed(tmp_path, "v1.14")
    _, r = _analysed(tmp_path, "v1.14", {"vehicle_land_detected": ("landed",)}, "no-landed")
    assert "landed" in r["missing"]["vehicle_land_detected fields"]
    assert r["setpoint_tracking"]["position"]["counted"].startswith(
        "armed in a position-controlled mode: ")
    t, est = uf.estimate(ulog)
    t_sp, sp = uf.setpoints(ulog)
    armed = np.isin(uf.state(ulog, "vehicle_status", "nav_state", t), uf.POSITION_NAV) & \
        (uf.state(ulog, "vehicle_status", "arming_state", t) == uf.ARMED)
    want = uf.tracking(t, est, t_sp, sp, armed)
    got = r["setpoint_tracking"]["position"]["estimate"]
    assert got["samples"] == want["n"] > full["setpoint_tracking"]["position"]["estimate"][
        "samples"]
    assert got["horizontal"]["rms_m"] == pytest.approx(want["h"], rel=1e-6)


def test_trajectory_setpoint_without_a_position_falls_back(tmp_path):
    """v1.10 logs both setpoint topics; a trajectory_setpoint without x, y, z leaves
    vehicle_local_position_setpoint's; without either, the setpoint figures are named."""
    _, r = _analysed(tmp_path, "v1.10", {"trajectory_setpoint": ("x", "y", "z")}, "ts")
    assert r["setpoint_tracking"]["position"]["reference"] == "vehicle_local_position_setpoint"
    xyz = ("x", "y", "z")
    _, r = _analysed(tmp_path, "v1.12", {"trajectory_setpoint": xyz,
                                         "vehicle_local_position_setpoint": xyz}, "none")
    assert "position_setpoints" in r["missing"] and "position" not in r["setpoint_tracking"]
    assert r["tracking_rms_m"] is None and r["flight"]["distance_m"] is not None


def test_attitude_setpoints_of_every_release(tmp_path):
    """q_d where valid; PX4 before v1.11 marks it with q_d_valid, and a row it marks
    invalid is read from roll_body / pitch_body / yaw_body (until v1.15); from v1.16 q_d
    alone."""
    _, full = _analysed(tmp_path, "v1.5")
    spec = flight("v1.5")
    sp = next(t for t in spec.topics if t.name == "vehicle_attitude_setpoint")
    half = len(sp.columns["timestamp"]) // 2
    sp.columns["q_d"][:half] = 0.0
    sp.columns["q_d_valid"][:half] = 0
    path = write_ulog(tmp_path / "q_d_valid.ulg", spec)
    att = analyze(path).result["setpoint_tracking"]["attitude"]
    for axis in ("roll", "pitch", "yaw"):
        assert att[axis]["rms_deg"] == pytest.approx(
            full["setpoint_tracking"]["attitude"][axis]["rms_deg"], rel=1e-4), axis
    _, r = _analysed(tmp_path, "v1.16", {"vehicle_attitude_setpoint": ("q_d",)}, "no-q_d")
    assert "q_d" in r["missing"]["attitude_setpoints"] and "attitude" not in r[
        "setpoint_tracking"]


def test_failsafe_flags_without_the_modes_requirement(tmp_path):
    """The offboard signal is lost in AUTO_LAND, which does not need it: an info event;
    a log without mode_req_offboard_signal cannot tell, reports it as a failsafe and says
    why."""
    _, r = _analysed(tmp_path, "v1.14")
    assert r["flight"]["failsafes"] == []
    assert any(e["text"] == "vehicle: offboard_control_signal_lost set, not needed in "
               "AUTO_LAND" and e["t_s"] == pytest.approx(SIGNAL_LOST_S) for e in r["timeline"])
    _, r = _analysed(tmp_path, "v1.14", {"failsafe_flags": ("mode_req_offboard_signal",)},
                     "no-req")
    assert [x["text"] for x in r["flight"]["failsafes"]] == [
        "vehicle: failsafe flag offboard_control_signal_lost"]
    assert "mode_req_offboard_signal" in r["missing"]["failsafe_flags fields"]
