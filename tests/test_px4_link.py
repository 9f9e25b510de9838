"""The companion's link reads PX4 as PX4 means it (bridge/stamps.py, bridge/vehicle_link.py,
bridge/px4_events.py): its stamps, its system id, its parameters, its events.

A socket on 127.0.0.1 plays PX4's onboard link with the stamps PX4 SITL was recorded
sending (docs/px4-wire.md): GPS_RAW_INT at 0, HOME_POSITION at the time home was set,
SCALED_PRESSURE a baro sample 0.19 s old, alone in its datagram; the rest fresh. Then
the real firmware refuses to arm, and says why only in an EVENT.
"""

from __future__ import annotations

import socket
import time

import pytest
from mcap.reader import make_reader
from px4 import px4_start  # noqa: F401 - the fixture
from pymavlink.dialects.v20 import common as m

from bridge.flight_log import FlightLog
from bridge.link_errors import LinkError
from bridge.sitl_process import free_udp_port
from bridge.stamps import StampKind, clock_stamp_s, sample_stamp_s
from bridge.startup_pace import sitl_speed_factor
from bridge.vehicle_link import VehicleLink

PX4_SYSTEM = 6   # PX4 SITL instance 5


class _FakePx4:
    """PX4's onboard link as far as stamps go: system ``system``, boot time ``boot_s``
    at the first datagram, advancing with the wall clock."""

    def __init__(self, port: int, system: int = PX4_SYSTEM, boot_s: float = 30.0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", port)
        self.mav = m.MAVLink(None, srcSystem=system, srcComponent=1)
        self.t0, self.boot_s = time.monotonic(), boot_s

    def now_s(self) -> float:
        return self.boot_s + time.monotonic() - self.t0

    def send(self, *msgs) -> None:
        self.sock.sendto(b"".join(msg.pack(self.mav) for msg in msgs), self.addr)

    def heartbeat(self):
        return m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, 29,
                                           50593792, m.MAV_STATE_STANDBY, 3)

    def attitude(self):
        return m.MAVLink_attitude_message(int(self.now_s() * 1000), 0, 0, 0, 0, 0, 0)

    def close(self) -> None:
        self.sock.close()


def _drain(link: VehicleLink, wall_s: float) -> None:
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        link.poll(0.01, max_messages=100)


@pytest.mark.realtime
def test_px4s_stamps_move_the_clock_only_where_they_mean_now(tmp_path):
    """Issue 24: GPS_RAW_INT's 0 and HOME_POSITION's old stamp reset the clock estimate
    eight times a second; SCALED_PRESSURE alone in a datagram read as the clock running
    0.19 s ahead (every PX4 flight was refused at start-up); a heartbeat before any
    stamp was logged at 0."""
    port = free_udp_port()
    log_path = tmp_path / "px4.mcap"
    log = FlightLog(log_path)
    link = VehicleLink(f"udpin:127.0.0.1:{port}", log=log)
    px4 = _FakePx4(port)
    gcs = m.MAVLink(None, srcSystem=255, srcComponent=190)
    try:
        # a ground station's heartbeat first: not a vehicle
        px4.sock.sendto(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID,
                                                    0, 0, 0, 3).pack(gcs), px4.addr)
        px4.send(px4.heartbeat())          # before any stamp of the vehicle's
        _drain(link, 0.05)
        assert link.target == PX4_SYSTEM
        home_set_s = 3.8
        for k in range(40):                 # 2 s at 20 Hz, as PX4 interleaves them
            px4.send(px4.attitude())
            if k % 3 == 0:
                px4.send(m.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 65535, 65535, 0,
                                                       65535, 10))
            if k % 5 == 0:
                px4.send(m.MAVLink_home_position_message(
                    0, 0, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, int(home_set_s * 1e6)))
                px4.send(m.MAVLink_scaled_pressure_message(int((px4.now_s() - 0.19) * 1000),
                                                           1013.0, 0.0, 2000))
            if k == 20:
                px4.send(px4.heartbeat())
            _drain(link, 0.05)
        clock = link.clock
        assert clock.reboots == 0
        assert clock.rate_fitted and abs(clock.rate - 1.0) < 0.05
        assert abs(clock.now() - px4.now_s()) < 0.02
        assert link.max_clock_lead_s < 0.05, link.max_clock_lead_s
    finally:
        link.close()
        px4.close()
        log.close()
    stamps: dict[str, list[tuple[int, dict]]] = {}
    with open(log_path, "rb") as f:
        for _s, channel, msg in make_reader(f).iter_messages():
            stamps.setdefault(channel.topic, []).append((msg.publish_time, msg.log_time))
    everything = [p for recs in stamps.values() for p, _ in recs]
    assert everything and min(everything) > 0, "a record at publish_time 0"
    heartbeats = [p / 1e9 for p, _ in stamps["/mavlink/in/HEARTBEAT"]]
    # the first one, logged before any stamp, is put at the clock of its arrival
    assert abs(heartbeats[0] - 30.0) < 0.1, heartbeats
    homes = [p / 1e9 for p, _ in stamps["/mavlink/in/HOME_POSITION"]]
    assert min(homes) > 29.9, "HOME_POSITION logged at the time home was set"
    gps = [p / 1e9 for p, _ in stamps["/mavlink/in/GPS_RAW_INT"]]
    assert min(gps) > 29.9, "GPS_RAW_INT logged at its 0"


@pytest.mark.realtime
def test_an_asked_system_id_that_is_not_on_the_link_names_the_one_that_is():
    port = free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", target_system=99)
    px4 = _FakePx4(port)
    try:
        px4.send(px4.heartbeat())
        with pytest.raises(LinkError) as err:
            link.wait_heartbeat(0.5)
        text = str(err.value)
        assert "no heartbeat from system 99" in text and "system 6" in text, text
        assert link.target == 99
    finally:
        link.close()
        px4.close()


def test_the_stamp_table_agrees_with_what_px4_was_recorded_sending():
    """Each stamp the bridge reads as "now" was measured within 0.1 s of PX4's clock;
    the ones it does not trust were measured old, an event, UTC or 0 (the recording of
    PX4 SITL in tests/data/px4_onboard_stream.json)."""
    import json
    from pathlib import Path

    from bridge.stamps import STAMPS

    data = json.loads((Path(__file__).parent / "data" / "px4_onboard_stream.json").read_text())
    recorded = _recorded_stamp_classes(data)
    assert recorded, "the recording names no stamp classes"
    # the clock's own: measured fresh, and read as now
    for name, field in (("ATTITUDE", "time_boot_ms"), ("LOCAL_POSITION_NED", "time_boot_ms"),
                        ("SYSTEM_TIME", "time_boot_ms"), ("HIGHRES_IMU", "time_usec")):
        assert recorded[(name, field)] == "boot_now"
        assert STAMPS[name][:1] == (field,) and STAMPS[name][2] is StampKind.NOW
    for (name, field), meaning in recorded.items():
        entry = STAMPS.get(name)
        if meaning == "boot_now":
            # fresh on PX4: if read at all, as now or as a sample (never ahead of now).
            # PING is left out: its reply carries the asker's time, not the vehicle's.
            assert entry is None or (entry[0] == field and entry[2] in (
                StampKind.NOW, StampKind.SAMPLE)), (name, field, entry)
        else:
            assert entry is None or entry[0] != field or entry[2] is not StampKind.NOW, \
                (name, field, meaning, entry)


def _recorded_stamp_classes(data: dict) -> dict[tuple[str, str], str]:
    """(message, field) -> meaning class, from the recording's 1x run."""
    out = {}
    for key, stamp in data["runs"]["1x"]["stamps"].items():
        name, field = key.split(".")
        out[(name, field)] = stamp["class"]
    return out


def test_stamp_kinds_of_one_message_each():
    t = 12_345
    assert clock_stamp_s(m.MAVLink_attitude_message(t, 0, 0, 0, 0, 0, 0)) == 12.345
    baro = m.MAVLink_scaled_pressure_message(t, 1013.0, 0.0, 2000)
    assert clock_stamp_s(baro) is None and sample_stamp_s(baro) == 12.345
    home = m.MAVLink_home_position_message(0, 0, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, t)
    assert clock_stamp_s(home) is None and sample_stamp_s(home) is None
    gps = m.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 65535, 65535, 0, 65535, 10)
    assert clock_stamp_s(gps) is None and sample_stamp_s(gps) is None


def test_a_sitl_speed_factor_is_read_from_px4s_scaled_link_loss_timeouts():
    assert sitl_speed_factor(50.0, 25.0) == 5.0      # PX4_SIM_SPEED_FACTOR=5
    assert sitl_speed_factor(10.0, 5.0) == 1.0       # PX4's defaults: 1x
    assert sitl_speed_factor(30.0, 5.0) is None      # one changed by a person
    assert sitl_speed_factor(None, 5.0) is None      # not reported


@pytest.mark.slow
@pytest.mark.alone
def test_a_px4_refusal_to_arm_names_px4s_reason(px4_start, tmp_path):  # noqa: F811
    """Real PX4 says why it refuses to arm in an EVENT, not a STATUSTEXT: the bridge reads
    the vehicle's event definitions over MAVLink FTP and names the reason."""
    px4 = px4_start(speed_factor=1.0)
    log_path = tmp_path / "refused.mcap"
    log = FlightLog(log_path)
    link = VehicleLink(px4.url, log=log)
    try:
        link.wait_heartbeat(10.0)
        assert link.target == px4.system_id
        how = link.load_event_definitions()
        assert how.startswith("event definitions read from the vehicle"), how
        link.wait_for(lambda: link.state.prearm_ok, 30.0, "PX4 ready to arm")
        result, _ = link.command(m.MAV_CMD_DO_SET_MODE, 1, 4, 6)   # AUTO.LAND on the ground
        assert result == m.MAV_RESULT_ACCEPTED
        link.wait_for(lambda: link.state.mode_name == "LAND", 5.0, "LAND")
        result, reason = link.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert result != m.MAV_RESULT_ACCEPTED
        assert "Arming denied" in reason, reason
        assert not link.state.armed
    finally:
        link.close()
        log.close()
    with open(log_path, "rb") as f:
        texts = [msg.data for _s, _c, msg in make_reader(f).iter_messages(
            topics=["/vehicle/events"])]
    assert any(b"Arming denied" in t for t in texts), texts[-5:]
