"""Our vehicle on the wire against real PX4 SITL's onboard link, as recorded.

``tests/data/px4_onboard_stream.json`` holds what PX4 SITL (the SIH quadrotor, PX4 commit
02e73e3) said to a companion on its onboard link, recorded by ``python -m
tools.record_px4_stream``. The same procedures (``tools.record_px4_stream.facts``: the
stream, the parameters, the commands, the mission protocol, the mode sequence) are run
here against our vehicle, in process, on an in-memory link, its clock the companion's:
rates are in vehicle time, as PX4's are in its own clock. Every difference these tests
allow is listed below with its reason (``docs/px4-wire.md`` is the same list for a
person).
"""

from __future__ import annotations

import bisect
import json
import math
import socket
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as m

from bridge.startup_pace import sitl_speed_factor
from planner.mavlink_dialect import plan_ids_dialect
from sim.mavlink import telemetry
from sim.mavlink.memory_link import MemoryLink
from sim.mavlink.parameters import wire_to_int
from sim.mavlink.server import COMPONENT_ID, ServerConfig, VehicleServer
from sim.setpoint import Setpoint
from sim.simulation import SimConfig, Simulation
from tools import record_px4_stream as rec

RECORD = json.loads((Path(__file__).parent / "data" / "px4_onboard_stream.json").read_text())
PX4 = RECORD["runs"]["1x"]
PX4_5X = RECORD["runs"]["5x"]
INSTANCE = 33          # our vehicle plays PX4 SITL instance 33: system 34
STREAM_S = 15.0        # vehicle seconds of stream compared, as recorded

#: PX4 messages we do not send, or send at a rate PX4's is not within a factor 2 of: why
DELIBERATE_RATES = {
    "ATTITUDE": "30 Hz against PX4's 100: every message costs a lockstep flight and the "
                "UDP vehicle at 50x its encoding; 30 Hz is what MAVSDK and the bridge need",
    "ATTITUDE_TARGET": "not sent: the paper's autopilot (Eq. 27-32) has no attitude "
                       "setpoint in PX4's sense, only per-axis references inside nested "
                       "saturations",
    "POSITION_TARGET_LOCAL_NED": "sent while a setpoint is flown (OFFBOARD, auto modes in "
                                 "the air), at PX4's 10 Hz (the mode sequence checks it); "
                                 "disarmed on the ground there is none, where PX4 repeats "
                                 "its last",
    "SERVO_OUTPUT_RAW": "not sent: our motors are thrusts (N), not PWM; no client of ours "
                        "reads it",
    "VFR_HUD": "not sent: no client of ours reads it (MAVSDK only for fixed-wing metrics)",
    "DISTANCE_SENSOR": "not sent: the simulated vehicle has no rangefinder",
    "VIBRATION": "not sent: no vibration model",
    "PING": "not sent: PX4 pings its companion to measure the link; ours answers pings and "
            "sends none",
    "TIMESYNC (request)": "not sent: PX4 asks its companion for timesync; ours answers "
                          "TIMESYNC and asks none",
    "OPEN_DRONE_ID_LOCATION": "not sent: Remote ID, no client of ours",
    "OPEN_DRONE_ID_SYSTEM": "not sent: Remote ID, no client of ours",
    **{name: "not in pymavlink 2.4.50's common dialect, which our vehicle and its clients "
             "speak" for name in rec.UNKNOWN_NAMES.values()},
}
#: messages of ours PX4 does not send in the recorded stream: why
OURS_ONLY = {
    "SIM_STATE": "the simulator's ground truth, for the analysis (PX4 SITL keeps its own "
                 "off the onboard link)",
    "STATUSTEXT": "our events (PX4 sends them too, when there are any)",
}
#: stamp meanings that differ from PX4's: why (and what is checked instead)
DELIBERATE_STAMPS = {
    "SCALED_PRESSURE.time_boot_ms": "the barometer sample's time, as PX4's; ours samples "
                                    "at 50 Hz, so the sample is at most 20 ms old and "
                                    "measures as 'now' (PX4 SIH's is ~0.2 s old): "
                                    "test_scaled_pressure_is_stamped_with_the_baro_sample",
}
#: PX4 parameters whose value is ours, not PX4 SIH's (same type and unit): why
OWN_VALUES = {
    "MPC_TILTMAX_AIR": "the paper autopilot's tilt limit (35 deg; PX4 45), the same value "
                       "as MT_TILT_MAX_RAD",
    "MPC_THR_HOVER": "our airframe's hover thrust as a fraction of full thrust (PX4 SIH's "
                     "0.5 is its own airframe's)",
}
#: PX4 parameters our vehicle does not have: why
NOT_OURS = {
    "COM_RC_LOSS_T": "no RC link: nothing to time out",
}
#: command answers that differ: none. Capabilities PX4 sets that we do not: why
PX4_ONLY_CAPABILITIES = {
    "MAV_PROTOCOL_CAPABILITY_FTP": "no file system: MAVFTP is answered with a NAK, so that "
                                   "MAVProxy falls back to the parameter protocol at once",
    "MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET": "no attitude setpoints: the paper's "
                                                   "autopilot flies positions",
    "MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION": "termination is not simulated (a "
                                                  "geofence terminate lands instead)",
}
#: mission-protocol answers that differ: why
DELIBERATE_MISSIONS = {
    "upload 2 RALLY points right after an empty download, no MISSION_ACK sent":
        "PX4 holds a download, an empty one too, open until the client's MISSION_ACK and "
        "refuses an upload meanwhile (MAV_MISSION_ERROR); the protocol asks no ACK after "
        "a count of 0, and ours accepts the upload",
}


class _Deliver:
    def __init__(self, link: MemoryLink) -> None:
        self.link = link

    def write(self, data: bytes) -> None:
        self.link.deliver(data)


class OurCompanion(rec.Companion):
    """The recorder's companion on our vehicle, in process: an in-memory link to a
    ``VehicleServer`` playing PX4 SITL instance ``instance`` (system instance+1), the
    vehicle stepped one tick at a time; the companion's clock is the vehicle's."""

    def __init__(self, instance: int = INSTANCE, speedup: float = 1.0, seed: int = 3) -> None:
        cfg = ServerConfig(instance=instance, speedup=speedup, gcs=False)
        super().__init__(cfg.system_id, 1.0)   # its clock is the vehicle's: speed 1
        self.sim = Simulation(SimConfig(sensor_profile="gnss", seed=seed))
        self.link = MemoryLink("api", cfg.system_id, COMPONENT_ID)
        self.server = VehicleServer(self.sim, cfg, links=[self.link])
        self.mav.file = _Deliver(self.link)
        self.parser = plan_ids_dialect().MAVLink(None)
        self.parser.robust_parsing = True
        self._walls: list[tuple[float, float]] = []   # (vehicle s, Unix s)

    def now(self) -> float:
        return self.sim.t_s

    def vehicle_clock(self) -> tuple[float, float]:
        return 0.0, 1.0

    def wall_of(self, arrival: float) -> float:
        """The wall time at which the vehicle's tick ``arrival`` came out."""
        i = max(0, bisect.bisect_right(self._walls, (arrival, math.inf)) - 1)
        return self._walls[i][1]

    def pump(self, seconds: float) -> None:
        sim, server, outbox = self.sim, self.server, self.link.outbox
        end = sim.tick + max(1, round(seconds * sim.config.physics_rate_hz))
        while sim.tick < end:
            self._due(sim.t_s)
            server.step()
            server.poll()
            if outbox:
                self._walls.append((sim.t_s, time.time()))
            while outbox:
                for msg in self.parser.parse_buffer(outbox.popleft()) or []:
                    self._on(sim.t_s, msg)

    def close(self) -> None:
        self.server.close()


@pytest.fixture(scope="module")
def ours():
    """The recorder's facts of our vehicle (its own instance), as PX4's were recorded."""
    c = OurCompanion()
    try:
        rec.wait_ready(c)
        yield rec.facts(c, STREAM_S)
    finally:
        c.close()


def test_the_record_is_px4s_and_says_so():
    assert RECORD["firmware"]["commit"] == "02e73e3b6f4826a376d0805ee12e30b7538ada99"
    assert (Path(__file__).parent / "data" / "LICENSE-px4.md").is_file()
    assert PX4["system_id"] == PX4["instance"] + 1
    # PX4 SITL's rates are in its own clock: at 5x they are the same in vehicle time.
    for name, fact in PX4["messages"].items():
        other = PX4_5X["messages"].get(name)
        if other and fact["hz_vehicle"] >= 1.0 and name != "TIMESYNC (answer)":
            # (TIMESYNC answers follow the companion's requests, 5 Hz of wall time)
            assert other["hz_vehicle"] == pytest.approx(fact["hz_vehicle"], rel=0.1), name
    assert PX4_5X["vehicle_s_per_wall_s"] > 4.0


def test_every_px4_message_is_sent_at_a_rate_within_a_factor_2(ours):
    """Each message PX4 streams on its onboard link: ours within a factor of 2 of its
    rate (vehicle time), or listed in DELIBERATE_RATES with the reason."""
    mine = {k: v["hz_vehicle"] for k, v in ours["messages"].items()}
    for name, fact in PX4["messages"].items():
        px4_hz = fact["hz_vehicle"]
        if name in DELIBERATE_RATES:
            assert mine.get(name, 0.0) < 0.5 * px4_hz or mine.get(name, 0.0) > 2 * px4_hz, \
                f"{name} is listed as deliberately different but matches: unlist it"
            continue
        assert name in mine, f"{name}: PX4 sends it at {px4_hz} Hz, we do not"
        assert 0.5 * px4_hz <= mine[name] <= 2.0 * px4_hz, (name, mine[name], px4_hz)
    extra = set(mine) - set(PX4["messages"])
    assert extra <= set(OURS_ONLY), extra


def test_every_stamp_means_what_px4s_means(ours):
    for key, fact in PX4["stamps"].items():
        if key.split(".")[0] in DELIBERATE_RATES:
            continue   # a message we do not send
        assert key in ours["stamps"], key
        mine = ours["stamps"][key]["class"]
        if key in DELIBERATE_STAMPS:
            assert mine in ("boot_now", "boot_sample"), (key, mine)
            continue
        assert mine == fact["class"], (key, mine, fact["class"], ours["stamps"][key])
    assert PX4["stamps"]["SYSTEM_TIME.time_unix_usec"]["class"] == "utc"
    assert PX4["stamps"]["GPS_RAW_INT.time_usec"]["class"] == "zero"


def test_scaled_pressure_is_stamped_with_the_baro_sample():
    """PX4 stamps SCALED_PRESSURE with its barometer sample's boot time, not now; so
    does ours (its samples come at 50 Hz, on a 20 ms grid the physics ticks fall in)."""
    sim = Simulation(SimConfig(seed=1))
    server = VehicleServer(sim, ServerConfig(gcs=False), links=[MemoryLink("api")])
    ages = set()
    for _ in range(100):
        server.step()
        msg = telemetry.scaled_pressure(server)
        assert msg.time_boot_ms == round(sim.latest_baro.t_s * 1000)
        ages.add(server.time_boot_ms - msg.time_boot_ms)
    tick_ms = 1000 // sim.config.physics_rate_hz
    assert ages == set(range(0, 20, tick_ms))   # the sample's age, not the time it is sent
    server.close()


def test_parameters_answer_with_px4s_types_and_units(ours):
    params = ours["params"]
    for name, fact in PX4["params"].items():
        if name in NOT_OURS:
            assert params[name] is None, name
            continue
        assert params[name] is not None, f"{name}: PX4 answers, we do not"
        assert params[name]["param_type"] == fact["param_type"], (name, params[name], fact)
        want = fact["value"]
        if name == "MAV_SYS_ID":
            assert want == PX4["instance"] + 1 and params[name]["value"] == INSTANCE + 1
        elif name in OWN_VALUES:
            assert params[name]["value"] != want, f"{name} matches PX4 now: unlist it"
        else:
            assert params[name]["value"] == pytest.approx(want), (name, params[name], want)
    tilt = params["MPC_TILTMAX_AIR"]["value"]
    assert 5.0 <= tilt <= 89.0                          # degrees, as PX4's
    assert 0.0 < params["MPC_THR_HOVER"]["value"] < 1.0  # a fraction, as PX4's
    # A name the vehicle does not have: no PARAM_VALUE, a PARAM_ERROR, as PX4.
    for who in (PX4, ours):
        got = who["unknown_params"]["NO_SUCH_PARAM"]
        assert not got["PARAM_VALUE"] and got["PARAM_ERROR"]["error_name"] == \
            "MAV_PARAM_ERROR_DOES_NOT_EXIST"
    assert not PX4["unknown_params"]["MT_TILT_MAX_RAD"]["PARAM_VALUE"]   # PX4 has no MT_*


def test_speed_factor_parameters_are_px4_sitls():
    """At a speed-up X, COM_DL_LOSS_T = 10X and COM_OBC_LOSS_T = 5X with PX4's types, as
    PX4 SITL's start-up script sets them: the companion reads the factor from them
    (bridge.startup_pace.sitl_speed_factor), never from our own SIM_SPEED_FACTOR."""
    for speedup, px4 in ((1.0, PX4), (5.0, PX4_5X)):
        c = OurCompanion(speedup=speedup)
        try:
            c.pump(0.1)
            params, _ = rec.read_params(c)
        finally:
            c.close()
        for name in ("COM_DL_LOSS_T", "COM_OBC_LOSS_T"):
            assert params[name] == px4["params"][name], (speedup, name)
        assert sitl_speed_factor(params["COM_DL_LOSS_T"]["value"],
                                 params["COM_OBC_LOSS_T"]["value"]) == speedup
        # COM_OF_LOSS_T: PX4 SITL X s; ours stays PX4's 1 s (our launcher sets
        # max(1, 0.5X) itself: docs/px4-wire.md).
        assert px4["params"]["COM_OF_LOSS_T"]["value"] == speedup
        assert params["COM_OF_LOSS_T"]["value"] == 1.0


def test_mpc_tiltmax_air_is_the_autopilots_tilt_limit_in_degrees():
    c = OurCompanion()
    try:
        c.pump(0.1)
        table, gains = c.server.params, c.sim.autopilot.gains
        assert table.set("MPC_TILTMAX_AIR", 30.0) is None
        assert gains.tilt_max_rad == pytest.approx(math.radians(30.0))
        assert table.set("MT_TILT_MAX_RAD", 0.5) is None
        i = table.index_of("MPC_TILTMAX_AIR")
        assert table.wire_value(i)[1] == pytest.approx(math.degrees(0.5), rel=1e-6)
        assert table.set("MPC_TILTMAX_AIR", 0.5) is not None   # 0.5 deg: out of range
    finally:
        c.close()


def test_mpc_xy_vel_max_is_what_the_vehicle_limits_horizontal_speed_to():
    """PX4 caps every horizontal velocity setpoint at MPC_XY_VEL_MAX; so does ours (in
    OFFBOARD, and Mission/RTL's cruise speed)."""
    sim = Simulation(SimConfig(seed=1))
    v = sim.vehicle
    assert v.params.MPC_XY_VEL_MAX == PX4["params"]["MPC_XY_VEL_MAX"]["value"]
    assert v.set_offboard_setpoint(Setpoint(vel_ned_m_s=(30.0, 40.0, -1.0)), 0.0).accepted
    vn, ve, vd = v.offboard_setpoint.vel_ned_m_s
    assert math.hypot(vn, ve) == pytest.approx(v.params.MPC_XY_VEL_MAX)
    assert (vn / ve, vd) == (pytest.approx(0.75), -1.0)   # its direction and climb kept
    v.params.MPC_XY_CRUISE = 15.0
    assert v.navigator.cruise_m_s() == v.params.MPC_XY_VEL_MAX


def test_command_answers_match_px4s(ours):
    assert ours["commands"] == PX4["commands"]
    caps = set(ours["autopilot_version"]["capability_names"])
    px4_caps = set(PX4["autopilot_version"]["capability_names"])
    assert px4_caps - caps == set(PX4_ONLY_CAPABILITIES)


def test_the_mode_sequence_is_px4s(ours):
    """arm -> OFFBOARD -> HOLD -> LAND -> disarmed, as each HEARTBEAT shows it: the same
    custom modes, base modes and system states in the same order (PX4 SITL ends in Hold,
    disarmed); the same ACKs; POSITION_TARGET_LOCAL_NED at PX4's rate in OFFBOARD."""
    def states(run):
        return [(s["custom_mode"], s["armed"], s["base_mode"], s["system_status"])
                for s in run["modes"]["heartbeat_states"]]
    assert states(ours) == states(PX4)
    assert ours["modes"]["acks"] == PX4["modes"]["acks"]
    assert ours["modes"]["disarmed_by_itself"] and PX4["modes"]["disarmed_by_itself"]
    px4_hz = PX4["modes"]["POSITION_TARGET_LOCAL_NED_hz_in_offboard"]
    mine = ours["modes"]["POSITION_TARGET_LOCAL_NED_hz_in_offboard"]
    assert 0.5 * px4_hz <= mine <= 2.0 * px4_hz, (mine, px4_hz)


def test_mission_protocol_answers_match_px4s(ours):
    """MISSION_REQUEST_LIST of types 0, 1, 2; an upload, download and clear of two
    RALLY points (accepted, as PX4, not MAV_MISSION_UNSUPPORTED); MISSION_CURRENT's
    rally_points_id; the item counts PX4 allows per type."""
    mine, px4 = ours["missions"], PX4["missions"]
    assert set(mine) == set(px4)
    for key, fact in px4.items():
        if key in DELIBERATE_MISSIONS:
            assert mine[key]["ack"]["type"] == "MAV_MISSION_ACCEPTED"
            assert fact["ack"]["type"] == "MAV_MISSION_ERROR"
            continue
        assert mine[key] == fact, key
    assert mine["upload 2 RALLY points"]["ack"]["type"] == "MAV_MISSION_ACCEPTED"
    assert mine["MISSION_CURRENT after the rally upload"]["rally_points_id_is_the_ack_opaque_id"]


@pytest.mark.slow
@pytest.mark.realtime   # its vehicle runs at 5x of the wall clock (tests/conftest.py)
def test_instance_n_is_system_n_plus_1_on_px4s_ports_and_its_unix_time_is_the_walls():
    """Over UDP on PX4 SITL instance 37's ports, at 5x: HEARTBEAT from system 38,
    MAV_SYS_ID 38; SYSTEM_TIME.time_unix_usec on the wall clock while time_boot_ms runs
    at the speed-up (PX4 SITL's, recorded at 5x: the Unix time at the wall's rate)."""
    instance, speedup = 37, 5.0
    for port in (14540 + instance, 14580 + instance):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                pytest.skip(f"port {port} in use")
    server = VehicleServer(Simulation(SimConfig(seed=2)),
                           ServerConfig(instance=instance, speedup=speedup, gcs=False))
    stop = threading.Event()
    thread = threading.Thread(target=server.run, kwargs={"should_stop": stop.is_set},
                              daemon=True)
    thread.start()
    c = rec.UdpCompanion(instance, speedup)
    try:
        hb = c.wait("HEARTBEAT", 5.0)
        assert hb is not None and c.sysid == instance + 1   # it came from system N+1
        c.send(m.MAVLink_param_request_read_message(c.sysid, 1, b"MAV_SYS_ID", -1))
        value = c.wait("PARAM_VALUE", 2.0, lambda p: p.param_id == "MAV_SYS_ID")
        assert value is not None and wire_to_int(value.param_value) == instance + 1
        c.pump(2.0)
        times = [(msg.time_unix_usec / 1e6, msg.time_boot_ms / 1e3) for _, msg in c.log
                 if msg.get_type() == "SYSTEM_TIME"]
        assert len(times) >= 5
        (u0, b0), (u1, b1) = times[0], times[-1]
        assert (u1 - u0) == pytest.approx((b1 - b0) / c.vehicle_clock()[1], rel=0.1)
        assert abs(u1 - time.time()) < 1.0
        assert c.vehicle_clock()[1] == pytest.approx(speedup, rel=0.2)
    finally:
        c.close()
        stop.set()
        thread.join(5.0)
        server.close()
