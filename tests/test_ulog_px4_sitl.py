"""`mintime analyze` on the ULog PX4 SITL writes itself, recorded here: real PX4 firmware
(SIH quadrotor, PX4's default logging profile: its SIH ground truth among the topics),
armed, taken off, moved 8 m north and landed by MAVLink commands alone, then stopped
(SIGTERM closes the ULog). Its figures are checked against pyulog and numpy: the
estimation error against SIH's ground truth, the truth and the estimate against PX4's
own setpoints in the modes that follow them, the flight time and the log's duration.

Every time here is PX4's clock; no wall-clock time is asserted (the waits are bounded
only so that a PX4 that never answers fails the test).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import ulog_figures as uf
from px4 import require_px4, worker_instances
from pymavlink import mavutil
from pyulog import ULog

from tools.analysis.summary import analyze
from tools.px4_sitl import ports_free, start_px4

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

m = mavutil.mavlink
#: how far north the vehicle is sent (m), and how close counts as there
NORTH_M, THERE_M = 8.0, 1.0


class _Link:
    """Our end of PX4's onboard link: commands out, the newest of each message in."""

    def __init__(self, px4) -> None:
        self.conn = mavutil.mavlink_connection(px4.url, source_system=1,
                                               source_component=191, dialect="common")
        self.system = px4.system_id
        self.last: dict = {}

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.system, 1, command, 0, *p)

    def wait(self, what: str, done, timeout_s: float, resend=None) -> None:
        """Read until ``done()``, calling ``resend`` every half second; fails the test
        past ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while not done():
            now = time.monotonic()
            assert now < deadline, f"PX4 did not {what} within {timeout_s:g} s: {self.last}"
            if resend is not None and now >= next_send:
                resend()
                next_send = now + 0.5
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is not None and msg.get_srcSystem() == self.system:
                self.last[msg.get_type()] = msg

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)

    def local(self):
        return self.last.get("LOCAL_POSITION_NED")


def _fly(px4) -> None:
    link = _Link(px4)
    try:
        link.wait("arm", link.armed, 60,
                  lambda: link.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        link.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        link.wait("climb to 2 m", lambda: link.local() is not None and link.local().z < -2.0,
                  60)
        link.wait("report its position", lambda: "GLOBAL_POSITION_INT" in link.last, 30)
        g = link.last["GLOBAL_POSITION_INT"]
        lat = g.lat + round(math.degrees(NORTH_M / uf.EARTH_RADIUS_M) * 1e7)
        link.conn.mav.command_int_send(px4.system_id, 1, m.MAV_FRAME_GLOBAL_INT,
                                       m.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, math.nan,
                                       lat, g.lon, g.alt / 1000.0)
        link.wait(f"fly {NORTH_M:g} m north", lambda: link.local().x > NORTH_M - THERE_M, 60)
        link.command(m.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        link.wait("land and disarm", lambda: not link.armed(), 120)
    finally:
        link.conn.close()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The ULog of the flight (module docstring), on an instance of this worker's share
    of the tests' pool (``tests/px4.py``)."""
    source = require_px4()
    instance = next((n for n in worker_instances() if ports_free(n)), None)
    if instance is None:
        pytest.fail("no PX4 SITL instance of this worker has its ports free", pytrace=False)
    px4 = start_px4(instance, 5.0, workdir=tmp_path_factory.mktemp("px4"), source=source)
    try:
        _fly(px4)
    finally:
        status = px4.stop()
    assert status == 0, px4.console_text()[-2000:]
    ulogs = px4.ulogs()
    assert ulogs, px4.console_text()[-2000:]
    return ulogs[-1]


def test_sitl_estimation_error_is_pyulogs(recorded):
    ulog = ULog(str(recorded))
    err = uf.estimation_error(ulog)
    r = analyze(recorded).result
    assert "vehicle_local_position_groundtruth" in r["sources"]["truth"]
    assert r["estimation_rms_m"] == pytest.approx(
        np.sqrt(np.mean(np.sum(err * err, axis=1))), rel=1e-6)
    for k, axis in enumerate("ned"):
        assert r["estimation"]["position"][axis]["max_m"] == pytest.approx(
            np.max(np.abs(err[:, k])), rel=1e-6), axis
    assert r["estimation_inside_2sigma"] is not None


def test_sitl_truth_and_estimate_against_px4s_setpoints(recorded):
    ulog = ULog(str(recorded))
    t_sp, sp = uf.setpoints(ulog)
    r = analyze(recorded).result
    block = r["setpoint_tracking"]["position"]
    assert block["reference"] == "trajectory_setpoint"
    for name, (t, pos) in (("truth", uf.truth(ulog)), ("estimate", uf.estimate(ulog))):
        want = uf.tracking(t, pos, t_sp, sp, uf.counted(ulog, t))
        got = block[name]
        assert got["samples"] == want["n"], name
        assert got["horizontal"]["rms_m"] == pytest.approx(want["h"], rel=1e-6), name
        assert got["horizontal"]["max_m"] == pytest.approx(want["max"], rel=1e-6), name
        assert got["vertical"]["rms_m"] == pytest.approx(want["v"], rel=1e-6), name
    assert r["tracking_against"] == "trajectory_setpoint (truth)"
    assert r["tracking_rms_m"] == block["truth"]["horizontal"]["rms_m"]


def test_sitl_flight_time_modes_and_duration(recorded):
    ulog = ULog(str(recorded))
    r = analyze(recorded).result
    f = r["flight"]
    duration = (ulog.last_timestamp - ulog.start_timestamp) * 1e-6
    assert r["duration_s"] == pytest.approx(duration, abs=1e-6)
    assert f["log_duration_s"] == r["duration_s"]
    navs = [nav for _, nav, armed in uf.changes(ulog) if armed]
    assert {17, 4, 18} <= set(navs)     # AUTO_TAKEOFF, AUTO_LOITER (held, moved), AUTO_LAND
    modes = {x["mode"] for x in f["modes"] if x["armed"]}
    assert {"AUTO_TAKEOFF", "AUTO_LOITER", "AUTO_LAND"} <= modes
    t_est, _ = uf.estimate(ulog)
    assert f["flight_time_s"] == pytest.approx(uf.flight_time_s(ulog, t_est.max()), abs=1e-6)
    assert r["complete"] and set(r["missing"]) == {"reference"}
