"""`mintime analyze` on a MAVLink telemetry log (tlog) that MAVProxy recorded of one of our
own flights: MAVProxy sits between the vehicle and the bridge (as a ground station
routing a companion's link does), logs what both sides sent, and the analysis of its
tlog gives the figures of the bridge's own MCAP of that flight. Then a damaged, a cut and
an empty tlog.
"""

from __future__ import annotations

import json
import math
import os
import socket
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from lanes import alone
from pymavlink.dialects.v20 import common as m
from sitl import start_vehicle, stop_client

from bridge.sitl_process import free_udp_port
from tools.analysis.summary import analyze

#: the tests of the flight MAVProxy recorded (``recorded``, module-scoped): in the realtime
#: lane, the flight itself ``alone()`` (tests/lanes.py), its analysis beside the cpu lane
realtime = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[1]


def _first_datagram(port: int, timeout_s: float = 60.0) -> None:
    """Wait for MAVProxy to forward the vehicle's telemetry to ``port``: its start-up
    (a second or two of a core's time) is over before the bridge's own start-up check
    measures the link's timing."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        s.settimeout(timeout_s)
        s.recvfrom(2048)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """(tlog, mcap) of fast_2d flown at 2x through MAVProxy. (Not faster: MAVProxy's relay
    delays the telemetry by a share of a wall second, more vehicle time the higher the
    speed-up, and the bridge's start-up check refuses a link that late.)"""
    import MAVProxy  # noqa: F401 - a test dependency: missing, the test fails, not skips
    out = tmp_path_factory.mktemp("tlog")
    with alone():
        return _record(out / "flight.tlog", out / "flight.mcap")


def _record(tlog: Path, mcap: Path) -> tuple[Path, Path]:
    out = tlog.parent
    vehicle = start_vehicle(speedup=2.0, gcs=False)
    bridge_port = free_udp_port()
    proxy = subprocess.Popen(
        [sys.executable, "-m", "MAVProxy.mavproxy",
         f"--master=udpin:127.0.0.1:{vehicle.api_client_port}",
         f"--out=udpout:127.0.0.1:{bridge_port}", "--logfile", str(tlog),
         "--state-basedir", str(out / "mavproxy"), "--nowait"],
        stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        _first_datagram(bridge_port)
        fly = subprocess.run(
            [sys.executable, "-m", "tools.cli", "fly", "fast_2d", "--url",
             f"udpin:127.0.0.1:{bridge_port}", "--log", str(mcap), "--quiet"],
            cwd=ROOT, capture_output=True, text=True, timeout=300)
    finally:
        stop_client(proxy)
        vehicle.stop()
    assert fly.returncode == 0, fly.stdout + fly.stderr
    assert tlog.stat().st_size > 100_000
    return tlog, mcap


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", "analyze", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def _close(a, b, rel):
    """Nested figures equal to ``rel`` (floats), exactly otherwise; the counted spans
    (``spans_s``) to 0.1 s: where a mode change is timed by a message without a stamp of
    its own (a COMMAND_ACK), each recorder puts it at its own receipt, MAVProxy's tens of
    milliseconds before the bridge's."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            if k == "spans_s":
                assert np.allclose(np.array(a[k], float), np.array(b[k], float), atol=0.1)
                continue
            _close(a[k], b[k], rel)
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=rel, abs=1e-9)
    else:
        assert a == b


@pytest.mark.slow
@realtime
def test_a_mavproxy_tlog_gives_the_figures_of_our_mcap(recorded):
    tlog, mcap = recorded
    proc = _cli(str(tlog), str(mcap), "--json")
    assert proc.returncode == 0, proc.stderr
    t, m = json.loads(proc.stdout)
    assert t["format"] == "tlog" and m["format"] == "mcap" and t["complete"]
    # The same setpoints and truth through MAVProxy: the same tracking (to 1e-4: the
    # logs end at different times, and a sample at an edge can fall either way).
    _close({k: v for k, v in t["setpoint_tracking"].items() if k != "plan"},
           {k: v for k, v in m["setpoint_tracking"].items() if k != "plan"}, rel=1e-4)
    # side by side, the tlog of the same flight is lent our plan window, and counts there
    # what our MCAP counts
    assert t["setpoint_tracking"]["plan"]["same_flight"]["log"] == m["log"].split("/")[-1]
    for name in ("truth", "estimate"):
        _close(t["setpoint_tracking"]["plan"][name], m["setpoint_tracking"]["plan"][name],
               rel=1e-4)
    assert t["setpoint_tracking_window"] == m["setpoint_tracking_window"]
    assert t["tracking_against"] == "SET_POSITION_TARGET_LOCAL_NED (truth)"
    # Against the setpoints (the plan sampled at 50 Hz) as the MCAP is against the plan.
    assert t["tracking_max_m"] == pytest.approx(m["tracking_max_m"], rel=0.1, abs=0.01)
    assert t["tracking_rms_m"] == pytest.approx(m["tracking_rms_m"], rel=0.2)
    assert t["setpoint_rate_hz"] == pytest.approx(50.0, abs=1.0)
    assert t["link"]["telemetry"]["SIM_STATE"]["rate_hz"] == pytest.approx(30.0, abs=1.0)
    assert t["link_loss_fraction"] == 0.0
    modes = [(x["mode"], x["armed"]) for x in t["flight"]["modes"]]
    assert modes[:4] == [(x["mode"], x["armed"]) for x in m["flight"]["modes"]][:4]
    assert ("OFFBOARD", True) in modes and ("LAND", True) in modes
    for key in ("max_speed_horizontal_m_s", "max_tilt_deg", "flight_time_s"):
        assert t["flight"][key] == pytest.approx(m["flight"][key], rel=0.02), key
    assert t["estimation_rms_m"] is not None and t["missing"]["reference"].startswith(
        "a MAVLink telemetry log has no minimum-time plan")


def _record_after(data: bytes, pos: int) -> int:
    """The offset of the first tlog record (8-byte stamp, then a MAVLink frame) at or
    after ``pos``, walking the records from the file's start."""
    at = 0
    while at < pos:
        magic, length = data[at + 8], data[at + 9]
        if magic == 0xFD:
            at += 8 + 12 + length + (13 if data[at + 10] & 1 else 0)
        else:
            assert magic == 0xFE, f"no frame at record {at}"
            at += 8 + 8 + length
    return at


@pytest.mark.slow
@realtime
def test_a_damaged_or_cut_tlog_is_read_as_far_as_it_goes(recorded, tmp_path):
    tlog, _ = recorded
    data = bytearray(tlog.read_bytes())
    clean = analyze(tlog).result
    damaged = tmp_path / "damaged.tlog"
    mid = len(data) // 2
    data_d = data[:]
    data_d[mid:mid + 200] = b"\xa5" * 200
    damaged.write_bytes(bytes(data_d))
    r = analyze(damaged).result
    assert r["complete"] and any("corrupt" in n for n in r["reader_notes"])
    assert clean["messages"] - 20 < r["messages"] < clean["messages"]
    assert r["tracking_rms_m"] == pytest.approx(clean["tracking_rms_m"], rel=0.02)

    # The same damage over a frame from its message id on: the frame reads as one of an
    # id no dialect here defines, whose checksum cannot be checked; it is still reported
    # as possibly corrupt, and the reader resyncs after it.
    start = _record_after(data, mid)
    data_u = data[:]
    data_u[start + 8 + 7:start + 8 + 207] = b"\xa5" * 200  # from the message id on
    unknown = tmp_path / "unknown_id.tlog"
    unknown.write_bytes(bytes(data_u))
    r = analyze(unknown).result
    assert r["complete"] and any("UNKNOWN_10855845" in n and "corrupt" in n
                                 for n in r["reader_notes"]), r["reader_notes"]
    assert clean["messages"] - 20 < r["messages"] < clean["messages"]

    cut = tmp_path / "cut.tlog"
    # inside a frame's header: at mid + 5, one cut in a record's length lands on a record's
    # end, and the shorter file is a whole log
    cut.write_bytes(bytes(data[:_record_after(data, mid) + 8 + 5]))
    proc = _cli(str(cut), "--json")
    assert proc.returncode == 0 and "partial log" in proc.stderr, proc.stderr
    r = json.loads(proc.stdout)
    assert r["complete"] is False and "ends inside a MAVLink frame" in r["stopped_at"]
    assert r["messages"] < clean["messages"] * 0.6 and r["flight"]["modes"]

    empty, text = tmp_path / "empty.tlog", tmp_path / "notes.tlog"
    empty.write_bytes(b"")
    text.write_text("not telemetry\n" * 50)
    for path, needle in ((empty, "empty"), (text, "not a flight log")):
        proc = _cli(str(path))
        assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
        assert "Traceback" not in proc.stderr


def test_a_ground_station_tlog_of_another_vehicle(tmp_path):
    """A QGroundControl-style tlog: PX4 instance 1 (system 2) and the ground station's
    own heartbeats; no setpoints were sent, so the vehicle's POSITION_TARGET_LOCAL_NED
    reports are the reference, and ATTITUDE_TARGET is there for the attitude."""
    path = tmp_path / "gcs.tlog"
    vehicle = m.MAVLink(None, srcSystem=2, srcComponent=1)
    gcs = m.MAVLink(None, srcSystem=255, srcComponent=190)
    hold = 4 << 16 | 3 << 24  # PX4 AUTO.LOITER ("HOLD")
    armed = m.MAV_MODE_FLAG_SAFETY_ARMED | m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    q_sp = [math.cos(0.05), math.sin(0.05), 0.0, 0.0]  # roll 0.1 rad asked
    records, wall = [], 1.7e9
    for k in range(200):                      # 10 s at 20 Hz
        t_ms = 1000 + 50 * k
        wall += 0.05
        frames = []
        if k % 20 == 0:
            frames.append(vehicle.heartbeat_encode(m.MAV_TYPE_QUADROTOR,
                                                   m.MAV_AUTOPILOT_PX4, armed, hold, 4))
            records.append(struct.pack(">Q", int(wall * 1e6)) + gcs.heartbeat_encode(
                m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gcs))
        x = 0.02 * math.sin(k / 10)           # the vehicle wanders 2 cm about its target
        frames.append(vehicle.local_position_ned_encode(t_ms, x, 0.0, -5.0, 0, 0, 0))
        frames.append(vehicle.attitude_encode(t_ms, 0.09, 0.0, 0.0, 0, 0, 0))
        frames.append(vehicle.attitude_target_encode(t_ms, 0, q_sp, 0, 0, 0, 0.5))
        frames.append(vehicle.position_target_local_ned_encode(
            t_ms, m.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000, 0.0, 0.0, -5.0,
            0, 0, 0, 0, 0, 0, 0, 0))
        records += [struct.pack(">Q", int(wall * 1e6)) + f.pack(vehicle) for f in frames]
    path.write_bytes(b"".join(records))
    r = analyze(path).result
    assert r["format"] == "tlog" and r["flight"]["vehicle"].endswith("system 2")
    sp = r["setpoint_tracking"]
    assert sp["position"]["reference"].startswith("POSITION_TARGET_LOCAL_NED")
    est = sp["position"]["estimate"]
    assert est["n"]["max_m"] == pytest.approx(0.02, abs=1e-3)
    assert est["vertical"]["max_m"] == pytest.approx(0.0, abs=1e-6)
    assert sp["attitude"]["roll"]["rms_deg"] == pytest.approx(math.degrees(0.01), rel=1e-3)
    assert r["flight"]["modes"][0]["mode"] == "HOLD" and r["flight"]["modes"][0]["armed"]
    assert r["link"]["telemetry"]["LOCAL_POSITION_NED"]["rate_hz"] == pytest.approx(20.0)
    assert r["link_loss_fraction"] == 0.0 and r["missing"]["truth"].startswith("no SIM_STATE")


def test_a_tlog_cut_anywhere_in_a_record_is_a_partial_log(tmp_path):
    """A record is an 8-byte stamp and a frame; a log cut at any byte of one, its stamp
    included (pymavlink reads a short stamp and drops it), is partial and says where
    the last whole record ends; cut between records, it is complete."""
    from tools.analysis.tlog_reader import read_tlog

    vehicle = m.MAVLink(None, srcSystem=1, srcComponent=1)
    data, ends = b"", []
    for k in range(12):
        msg = vehicle.heartbeat_encode(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, 0, 0, 3) \
            if k % 3 == 0 else vehicle.local_position_ned_encode(100 * k, 1.0, 2.0, -3.0, 0, 0, 0)
        data += struct.pack(">Q", int(1.7e15 + 1e5 * k)) + msg.pack(vehicle)
        ends.append(len(data))
    path = tmp_path / "cut.tlog"
    for cut in range(ends[5], ends[8] + 1):
        path.write_bytes(data[:cut])
        r = read_tlog(path)
        last = max(e for e in ends if e <= cut)
        assert r.complete == (cut == last), cut
        assert r.bytes_read == last and r.messages == ends.index(last) + 1, cut
        if not r.complete:
            assert f"at byte {last} of {cut}" in r.stopped_at
