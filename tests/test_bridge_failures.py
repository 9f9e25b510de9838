"""`mintime fly` against vehicles that refuse, drop out or go silent: a clear message,
a non-zero exit, no hang, and a complete log every time."""

from __future__ import annotations

import subprocess
import sys

import pytest
from fake_vehicle import FakeVehicle
from mcap.reader import make_reader

from bridge.sitl_process import free_udp_port

# each starts a process (a vehicle or mintime fly)
pytestmark = [pytest.mark.slow, pytest.mark.realtime]


@pytest.fixture(scope="module")
def traj_file(tmp_path_factory, plan_2d_accurate):
    path = tmp_path_factory.mktemp("plan") / "paper_2d.json"
    plan_2d_accurate.trajectory.save(path)
    return path


def _fly(traj_file, port: int, log, timeout_s: float = 60.0, *extra: str):
    return subprocess.run([sys.executable, "-m", "tools.cli", "fly", str(traj_file), "--url",
                           f"udpin:127.0.0.1:{port}", "--log", str(log), *extra],
                          capture_output=True, text=True, timeout=timeout_s)


def _complete(log) -> dict:
    with open(log, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        return {ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
                for cid, ch in summary.channels.items()}


@pytest.mark.parametrize("behaviour, code, words", [
    ({"refuse_arm": True}, 2, ["arm refused", "TEMPORARILY_REJECTED", "battery too low"]),
    ({"refuse_offboard": True}, 2, ["OFFBOARD refused", "RC lost"]),
    ({"drop_offboard_after_s": 1.5}, 3, ["left OFFBOARD", "HOLD", "RC override"]),
    ({"silent_after_arm": True}, 5, ["not acknowledged"]),
])
def test_misbehaving_vehicle(tmp_path, traj_file, behaviour, code, words):
    port = free_udp_port()
    vehicle = FakeVehicle(port, **behaviour)
    vehicle.start()
    log = tmp_path / "flight.mcap"
    try:
        proc = _fly(traj_file, port, log)
    finally:
        vehicle.stop()
    assert proc.returncode == code, proc.stderr
    for word in words:
        assert word in proc.stderr, (word, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr
    topics = _complete(log)
    assert topics["/plan/trajectory"] == 1 and topics["/mavlink/in/HEARTBEAT"] > 0
    assert topics["/bridge/events"] >= 1


def test_plan_beyond_the_vehicles_limits_is_refused(tmp_path, traj_file):
    """PX4 reports MPC_TILTMAX_AIR (deg), MPC_THR_HOVER and MPC_THR_MAX (fractions of full
    thrust) and MPC_XY_VEL_MAX (m/s): the plan must fit, tilt and thrust with margin."""
    for params, words in (({"MPC_TILTMAX_AIR": 0.05}, "deg of tilt; the vehicle allows 0.1"),
                          ({"MPC_THR_HOVER": 0.9, "MPC_THR_MAX": 1.0},
                           "the plan needs 90 % of full thrust; the vehicle allows 100 %"),
                          ({"MPC_XY_VEL_MAX": 0.1}, "the vehicle allows 0.10 m/s")):
        port = free_udp_port()
        vehicle = FakeVehicle(port, params=params)
        vehicle.start()
        try:
            proc = _fly(traj_file, port, tmp_path / "f.mcap")
        finally:
            vehicle.stop()
        assert proc.returncode == 2, proc.stderr
        assert words in proc.stderr, proc.stderr
        assert vehicle.setpoints == 0 and not vehicle.armed  # refused before anything flew


def test_plan_far_from_the_vehicle_is_refused_unless_relative(tmp_path, traj_file):
    port = free_udp_port()
    vehicle = FakeVehicle(port, position_ned_m=(20.0, -3.0, 0.0), refuse_arm=True)
    vehicle.start()
    try:
        far = _fly(traj_file, port, tmp_path / "a.mcap")
        shifted = _fly(traj_file, port, tmp_path / "b.mcap", 60.0, "--relative")
    finally:
        vehicle.stop()
    assert far.returncode == 2
    assert "the plan starts at N 0.00 E 0.00 m but the vehicle is at N 20.00 E -3.00 m" \
        in far.stderr
    assert "plan shifted by (20.00, -3.00) m" in shifted.stderr
    assert "arm refused" in shifted.stderr  # it went on to arming


def test_udpout_reaches_a_vehicle_that_answers_its_sender(tmp_path, traj_file):
    """``udpout:`` sends first; the vehicle answers the sender (PX4 behaviour)."""
    vehicle = FakeVehicle(free_udp_port(), refuse_arm=True)  # its first remote: nobody
    vehicle.start()
    try:
        proc = subprocess.run([sys.executable, "-m", "tools.cli", "fly", str(traj_file),
                               "--url", f"udpout:127.0.0.1:{vehicle.port}", "--log",
                               str(tmp_path / "f.mcap")], capture_output=True, text=True,
                              timeout=60)
    finally:
        vehicle.stop()
    assert proc.returncode == 2 and "battery too low" in proc.stderr, proc.stderr


def test_silent_vehicle_is_reported_as_lost(tmp_path, traj_file):
    """A vehicle that stops talking mid-flight: link loss detected, no hang."""
    port = free_udp_port()
    vehicle = FakeVehicle(port, drop_offboard_after_s=None)
    vehicle.start()
    log = tmp_path / "flight.mcap"
    import threading

    def go_silent() -> None:
        while vehicle.setpoints < 200:  # well into the flight's setpoint stream
            if vehicle._halt.wait(0.01):
                return
        vehicle.silent = True

    watcher = threading.Thread(target=go_silent, daemon=True)
    watcher.start()
    try:
        proc = _fly(traj_file, port, log, 60.0)
    finally:
        vehicle.stop()
    assert proc.returncode == 4, proc.stderr
    assert "lost the vehicle" in proc.stderr
    _complete(log)


def test_no_vehicle_at_all(tmp_path, traj_file):
    proc = _fly(traj_file, free_udp_port(), tmp_path / "f.mcap", 60.0, "--connect-timeout", "2")
    assert proc.returncode == 4
    assert "no vehicle on udpin:127.0.0.1:" in proc.stderr
    _complete(tmp_path / "f.mcap")
