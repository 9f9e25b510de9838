"""`mintime sim` over real UDP on 127.0.0.1, driven by a pymavlink client."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as m
from sitl import HOLD, LAND, OFFBOARD, TAKEOFF, Client, free_udp_port, start_vehicle, wait_ready

from bridge.px4_modes import set_mode_params

# each starts a process (a vehicle or mintime fly)
pytestmark = [pytest.mark.slow, pytest.mark.realtime]

@pytest.fixture
def vehicle():
    """At 10x, with the launcher's offboard-loss headroom (COM_OF_LOSS_T 5 s simulated,
    0.5 s of wall time): one host stall does not drop OFFBOARD mid-test."""
    v = start_vehicle(speedup=10.0)
    yield v
    v.stop()


@pytest.fixture
def px4_default_client():
    """A client of a vehicle that keeps PX4's own COM_OF_LOSS_T (1 s)."""
    v = start_vehicle("--param", "COM_OF_LOSS_T=1", speedup=10.0)
    try:
        c = Client(v.api_client_port)
        c.heartbeat()
        yield c
        c.close()
    finally:
        v.stop()


@pytest.fixture
def client(vehicle):
    c = Client(vehicle.api_client_port)
    c.heartbeat()
    yield c
    c.close()


def test_heartbeat_identity_and_streams(client):
    hb = client.mode()
    assert hb is not None
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.type == m.MAV_TYPE_QUADROTOR and hb.autopilot == m.MAV_AUTOPILOT_PX4
    assert hb.custom_mode == HOLD and hb.base_mode & 1 and not hb.base_mode & 128
    assert hb.mavlink_version == 3
    # Count every stream over ~4 s of simulation time (timestamps are simulation time).
    # PX4 SITL's onboard-link rates where cheap (docs/px4-wire.md, tests/test_px4_wire.py)
    want = {"ATTITUDE": 30, "ATTITUDE_QUATERNION": 30, "LOCAL_POSITION_NED": 30,
            "GLOBAL_POSITION_INT": 30, "HIGHRES_IMU": 50, "ODOMETRY": 30, "SIM_STATE": 30,
            "ALTITUDE": 10, "EXTENDED_SYS_STATE": 5, "GPS_RAW_INT": 8, "SYS_STATUS": 5,
            "ESTIMATOR_STATUS": 1, "HEARTBEAT": 1, "BATTERY_STATUS": 0.5, "SYSTEM_TIME": 1,
            "SCALED_PRESSURE": 1, "HOME_POSITION": 0.5}
    counts = dict.fromkeys(want, 0)
    t_first = t_last = None
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        msg = client.conn.recv_match(blocking=True, timeout=1.0)
        if msg is None:
            continue
        if msg.get_type() == "SYSTEM_TIME":
            t_first = t_first or msg.time_boot_ms
            t_last = msg.time_boot_ms
        if msg.get_type() in counts and t_first is not None:
            counts[msg.get_type()] += 1
        if t_first is not None and t_last - t_first >= 8000:
            break
    span_s = (t_last - t_first) / 1000.0
    assert span_s >= 8.0
    for name, hz in want.items():
        rate = counts[name] / span_s
        assert abs(rate - hz) <= max(0.1 * hz, 1.0 / span_s + 0.01), (name, rate, hz)


def test_arm_takeoff_offboard_families_hold_land_disarm(client):
    wait_ready(client)
    ack = client.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == m.MAV_RESULT_ACCEPTED
    assert ack.target_system == 245 and ack.target_component == 190
    assert client.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
    hb = client.wait("HEARTBEAT", 5, lambda h: h.base_mode & 128)
    assert hb is not None and hb.system_status == m.MAV_STATE_ACTIVE

    assert client.command(m.MAV_CMD_NAV_TAKEOFF).result == m.MAV_RESULT_ACCEPTED
    assert client.mode(5, want=TAKEOFF) is not None
    assert client.mode(30, want=HOLD) is not None
    pos = client.wait("LOCAL_POSITION_NED", 5)
    assert abs(pos.z + 2.5) < 0.2

    # Offboard with the position family (MAVSDK's 2552), then each other family. The
    # stream never pauses (the vehicle's COM_OF_LOSS_T is 0.5 s of wall time at 10x).
    target = (2.0, 1.0, -3.0)

    def stream_until(mask, cond, timeout_s=40.0, msg_type="LOCAL_POSITION_NED", **kw):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            client.setpoint(mask, **kw)
            msg = client.wait(msg_type, 0.05)
            if msg is not None and cond(msg):
                return msg
        return None

    client.setpoint(2552, pos=target, yaw=0.5)
    armed_custom = 1 | 128   # base_mode as a GCS may send it, SAFETY_ARMED included
    assert client.command(m.MAV_CMD_DO_SET_MODE, armed_custom,
                          *set_mode_params("OFFBOARD")[1:]).result == m.MAV_RESULT_ACCEPTED
    assert stream_until(2552, lambda h: h.custom_mode == OFFBOARD and h.get_srcComponent() == 1,
                        5, "HEARTBEAT", pos=target, yaw=0.5) is not None

    def near(target, tol=0.15):
        return lambda p: math.dist((p.x, p.y, p.z), target) < tol

    assert stream_until(2552, near(target), pos=target, yaw=0.5) is not None
    tgt = stream_until(2552, lambda t: True, 5, "POSITION_TARGET_LOCAL_NED", pos=target,
                       yaw=0.5)
    assert tgt.type_mask == 2552 and abs(tgt.x - 2.0) < 1e-6
    # Velocity (2503): east at 0.5 m/s.
    assert stream_until(2503, lambda p: p.vy > 0.4, vel=(0, 0.5, 0), yaw=0.5) is not None
    # Position + velocity (2496) and position + velocity + acceleration (2048).
    t2 = (0.0, 0.0, -2.5)
    assert stream_until(2496, near(t2), pos=t2, vel=(0, 0, 0), yaw=0.0) is not None
    assert stream_until(2048, near(t2, 0.1), pos=t2, vel=(0, 0, 0), acc=(0, 0, 0),
                        yaw=0.0) is not None
    # Body-frame velocity with yaw rate (MAVSDK's 1479, BODY_NED).
    assert stream_until(1479, lambda p: math.hypot(p.vx, p.vy) > 0.3, frame=8,
                        vel=(0.5, 0, 0), yaw_rate=0.2) is not None
    # Acceleration only (3135): a gentle push north.
    assert stream_until(3135, lambda p: p.vx > 0.2, acc=(0.3, 0, 0)) is not None
    # Back to position, then Hold, Land, and the vehicle disarms itself on the ground.
    assert stream_until(2552, near(t2, 0.3), pos=t2, yaw=0.0) is not None
    assert client.command(m.MAV_CMD_DO_SET_MODE,
                          *set_mode_params("LOITER")).result == m.MAV_RESULT_ACCEPTED
    assert client.mode(5, want=HOLD) is not None
    assert client.command(m.MAV_CMD_NAV_LAND).result == m.MAV_RESULT_ACCEPTED
    assert client.mode(5, want=LAND) is not None
    ess = client.wait("EXTENDED_SYS_STATE", 60,
                      lambda s: s.landed_state == m.MAV_LANDED_STATE_ON_GROUND)
    assert ess is not None
    disarmed = client.wait("HEARTBEAT", 30, lambda h: not h.base_mode & 128)
    # Disarmed, it shows Hold, as PX4 SITL does after a landing: it can be armed again.
    assert disarmed is not None and disarmed.custom_mode == HOLD
    assert client.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
    assert client.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == m.MAV_RESULT_ACCEPTED


def test_commands_protocol_details(client):
    assert client.command(31000).result == m.MAV_RESULT_UNSUPPORTED
    assert client.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(2, 1), timeout_s=1.5) \
        is None  # another system: ignored, no ACK
    assert client.command(m.MAV_CMD_DO_SET_MODE, 1, 9, 9).result == m.MAV_RESULT_DENIED
    assert client.command(m.MAV_CMD_DO_SET_MODE, math.nan, math.nan, math.nan).result \
        == m.MAV_RESULT_DENIED
    ack = client.command(m.MAV_CMD_DO_SET_MODE, *set_mode_params("OFFBOARD"))
    assert ack.result == m.MAV_RESULT_TEMPORARILY_REJECTED  # no setpoint yet
    assert client.command(m.MAV_CMD_REQUEST_MESSAGE, 148).result == m.MAV_RESULT_ACCEPTED
    ver = client.wait("AUTOPILOT_VERSION", 3)
    assert ver is not None and ver.flight_sw_version == 0x010F00FF
    assert ver.capabilities & m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert client.command(m.MAV_CMD_REQUEST_MESSAGE, 242).result == m.MAV_RESULT_ACCEPTED
    assert client.wait("HOME_POSITION", 3) is not None
    assert client.command(m.MAV_CMD_REQUEST_MESSAGE, 9999).result == m.MAV_RESULT_DENIED
    # SET_MESSAGE_INTERVAL: ATTITUDE off, then back at 5 Hz.
    assert client.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1).result \
        == m.MAV_RESULT_ACCEPTED
    client.conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.3)  # drain in flight
    assert client.wait("ATTITUDE", 1.0) is None
    assert client.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 200000).result \
        == m.MAV_RESULT_ACCEPTED
    a1 = client.wait("ATTITUDE", 2.0)
    a2 = client.wait("ATTITUDE", 2.0)
    assert a1 and a2 and 150 <= a2.time_boot_ms - a1.time_boot_ms <= 250
    assert client.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1000).result \
        == m.MAV_RESULT_FAILED   # as PX4 SITL answers it
    # COMMAND_INT works as COMMAND_LONG does.
    client.conn.mav.command_int_send(1, 1, 0, 31000, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = client.wait("COMMAND_ACK", 3, lambda a: a.command == 31000)
    assert ack.result == m.MAV_RESULT_UNSUPPORTED
    # TIMESYNC, PING, MAVFTP NAK, empty mission.
    client.conn.mav.timesync_send(0, 123456)
    ts = client.wait("TIMESYNC", 3, lambda t: t.ts1 == 123456)
    assert ts is not None and ts.tc1 > 0
    client.conn.mav.ping_send(777, 5, 0, 0)
    pong = client.wait("PING", 3, lambda p: p.time_usec == 777)
    assert pong.target_system == 245 and pong.seq == 5
    payload = [0] * 251
    payload[0], payload[3] = 7, 4  # seq 7, OpenFileRO
    client.conn.mav.file_transfer_protocol_send(0, 1, 1, payload)
    ftp = client.wait("FILE_TRANSFER_PROTOCOL", 3)
    assert ftp.payload[3] == 129 and ftp.payload[5] == 4 and ftp.payload[0] == 8
    client.conn.mav.mission_request_list_send(1, 1)
    assert client.wait("MISSION_COUNT", 3).count == 0


def test_parameters_read_list_set(client):
    client.conn.mav.param_request_read_send(1, 1, b"SYS_AUTOSTART", -1)
    pv = client.wait("PARAM_VALUE", 3, lambda p: p.param_id == "SYS_AUTOSTART")
    assert pv.param_type == 6
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 10015  # bytewise
    client.conn.mav.param_request_list_send(1, 1)
    first = client.wait("PARAM_VALUE", 3)
    names = {first.param_id}
    while len(names) < first.param_count:
        pv = client.wait("PARAM_VALUE", 3)
        assert pv is not None, f"only {len(names)} of {first.param_count} parameters"
        names.add(pv.param_id)
    assert {"COM_OF_LOSS_T", "MIS_TAKEOFF_ALT", "MT_K_PHI1", "MT_M_THETA2"} <= names
    client.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 4.0, 9)
    pv = client.wait("PARAM_VALUE", 3, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
    assert pv.param_value == 4.0
    client.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", math.nan, 9)  # refused
    text = client.wait("STATUSTEXT", 3, lambda s: "param set refused" in s.text)
    assert text is not None  # the reason comes first, then the value still in force
    pv = client.wait("PARAM_VALUE", 3, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
    assert pv.param_value == 4.0


def test_parameters_set_at_start_up():
    """``mintime sim --param NAME=VALUE``: in force from the first PARAM_VALUE."""
    v = start_vehicle("--param", "COM_OF_LOSS_T=2.5", "--param", "mis_takeoff_alt=3",
                      speedup=10.0, gcs=False)
    try:
        assert "COM_OF_LOSS_T=2.5" in v.banner
        c = Client(v.api_client_port)
        for name, value in (("COM_OF_LOSS_T", 2.5), ("MIS_TAKEOFF_ALT", 3.0)):
            c.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
            pv = c.wait("PARAM_VALUE", 3, lambda p, n=name: p.param_id == n)
            assert pv is not None and pv.param_value == value
        c.close()
    finally:
        v.stop()


@pytest.mark.parametrize("arg, words", [
    ("NO_SUCH_PARAM=1", "unknown parameter NO_SUCH_PARAM"),
    ("COM_OF_LOSS_T=1000", "outside"),
    ("COM_OF_LOSS_T=nan", "outside"),
    ("SYS_AUTOSTART=4001", "read-only"),
    ("COM_OF_LOSS_T", "expected NAME=VALUE"),
    ("COM_OF_LOSS_T=fast", "expected NAME=VALUE"),
])
def test_a_bad_start_up_parameter_is_refused(arg, words):
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "sim", "--no-gcs", "--api-port",
                           "0", "--api-remote-port", str(free_udp_port()), "--param", arg],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert words in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def test_failsafe_over_udp(px4_default_client):
    """Stop the stream in OFFBOARD: Hold within COM_OF_LOSS_T + one control period.

    The last setpoint is followed in the same poll by a TIMESYNC request, whose answer
    carries the simulation time it was handled at; POSITION_TARGET_LOCAL_NED at 250 Hz
    shows when the target switched from ours (mask 2552) to the Hold target.
    """
    client = px4_default_client
    wait_ready(client)
    # Streams this test does not read are turned off, so that at 10x the client keeps up
    # with POSITION_TARGET_LOCAL_NED at 250 Hz and no datagram is dropped by its socket.
    for msg_id in (105, 331, 31, 108, 33, 32, 30):
        assert client.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1).result \
            == m.MAV_RESULT_ACCEPTED
    assert client.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
    assert client.command(m.MAV_CMD_NAV_TAKEOFF).result == m.MAV_RESULT_ACCEPTED
    assert client.mode(30, want=HOLD) is not None
    assert client.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, 85, 4000).result \
        == m.MAV_RESULT_ACCEPTED
    client.setpoint(2552, pos=(0, 0, -2.5))
    assert client.command(m.MAV_CMD_DO_SET_MODE,
                          *set_mode_params("OFFBOARD")).result == m.MAV_RESULT_ACCEPTED
    # The stream goes on while the heartbeat that shows OFFBOARD is awaited: it comes
    # once a simulated second, and COM_OF_LOSS_T is one simulated second too.
    offboard, deadline = None, time.monotonic() + 5
    while offboard is None and time.monotonic() < deadline:
        client.setpoint(2552, pos=(0, 0, -2.5))
        offboard = client.wait("HEARTBEAT", 0.01, lambda h: h.get_srcComponent() == 1
                               and h.custom_mode == OFFBOARD)
    assert offboard is not None
    for _ in range(10):
        client.setpoint(2552, pos=(0, 0, -2.5))
        assert client.wait("POSITION_TARGET_LOCAL_NED", 2, lambda t: t.type_mask == 2552)
    client.setpoint(2552, pos=(0, 0, -2.5))
    client.conn.mav.timesync_send(0, 42)
    ts = client.wait("TIMESYNC", 3, lambda t: t.ts1 == 42)
    t_last_ms = ts.tc1 / 1e6
    # The Hold target and the failsafe STATUSTEXT come in the same tick or one apart,
    # in either order: read until both were seen.
    hold = text = None
    deadline = time.monotonic() + 10
    while (hold is None or text is None) and time.monotonic() < deadline:
        msg = client.conn.recv_match(type=["POSITION_TARGET_LOCAL_NED", "STATUSTEXT"],
                                     blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT" and "failsafe" in msg.text:
            text = msg
        elif msg.get_type() == "POSITION_TARGET_LOCAL_NED" and msg.type_mask != 2552 \
                and hold is None:
            hold = msg
    assert hold is not None and text is not None
    elapsed_s = (hold.time_boot_ms - t_last_ms) / 1000.0
    # Not before COM_OF_LOSS_T (1 s; time_boot_ms has 1 ms resolution), and within one
    # control period (4 ms) plus one POSITION_TARGET period (4 ms) after it.
    assert 1.0 - 0.001 <= elapsed_s <= 1.0 + 0.004 + 0.004 + 0.001, elapsed_s
    hb = client.mode(5, want=HOLD)
    assert hb is not None and hb.system_status == m.MAV_STATE_CRITICAL


def test_signing():
    key = bytes(range(32))
    v = start_vehicle("--signing-key", key.hex(), speedup=10.0)
    try:
        unsigned = Client(v.api_client_port)
        unsigned.heartbeat()
        assert unsigned.mode(5) is not None                 # heartbeats still flow
        assert unsigned.command(31000, timeout_s=1.5) is None  # unsigned command dropped
        unsigned.close()
        signed = Client(v.api_client_port, key=key)
        signed.heartbeat()
        ack = signed.command(31000)
        assert ack is not None and ack.result == m.MAV_RESULT_UNSUPPORTED
        assert ack._signed
        status = signed.wait("SYS_STATUS", 5, lambda s: s.errors_count3 > 0)
        assert status is not None  # the dropped unsigned command was counted
        signed.close()
    finally:
        v.stop()
    # A passphrase works the same (SHA-256, as MAVProxy).
    v = start_vehicle("--signing-key", "correct horse", speedup=10.0, gcs=False)
    try:
        import hashlib

        c = Client(v.api_client_port, key=hashlib.sha256(b"correct horse").digest())
        c.heartbeat()
        assert c.command(31000).result == m.MAV_RESULT_UNSUPPORTED
        c.close()
    finally:
        v.stop()
