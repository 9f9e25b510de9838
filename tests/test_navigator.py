"""Mission (AUTO.MISSION) and RTL (AUTO.RTL) on the headless vehicle.

Missions are loaded as local NavItems (``Vehicle.load_mission``), as the MAVLink mission
protocol hands them over; the vehicle flies on its estimate, the truth measures it.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as m

from planner.geodetic import Home
from sim.leg_reference import ERR_MAX_M, LegReference, corner_speed
from sim.mavlink.commands import (
    ACCEPTED,
    DENIED,
    TEMPORARILY_REJECTED,
    Command,
    handle_command,
)
from sim.mavlink.telemetry import extended_sys_state
from sim.mavlink.vehicle_params import build_param_table
from sim.mission_items import MissionState, NavItem, NavKind
from sim.modes import FlightMode
from sim.nav_state import NavState
from sim.navigator import Navigator
from sim.simulation import SimConfig, Simulation
from sim.vehicle_params import VehicleParams

WP, TAKEOFF, LAND, RTL, SPEED = (NavKind.WAYPOINT, NavKind.TAKEOFF, NavKind.LAND,
                                 NavKind.RTL, NavKind.CHANGE_SPEED)


def _ready(seed: int = 1) -> Simulation:
    sim = Simulation(SimConfig(seed=seed))
    assert sim.run_until(lambda s: s.estimate().healthy, 30.0), "EKF never converged"
    return sim


def _fly(sim: Simulation, until, timeout_s: float, every_s: float = 0.02) -> list[tuple]:
    """Step until ``until(sim)``; samples (t, truth position, horizontal truth speed,
    current seq, estimated heading)."""
    samples = []
    end = sim.t_s + timeout_s
    while sim.t_s < end and not until(sim):
        sim.run_for(every_s)
        tr = sim.truth()
        samples.append((sim.t_s, tr.pos_ned_m, math.hypot(*tr.vel_ned_m_s[:2]),
                        sim.vehicle.mission_seq, sim.estimate().psi_rad))
    assert until(sim), f"not done after {timeout_s} s: {sim.vehicle.events[-3:]}"
    return samples


def _texts(sim: Simulation) -> list[str]:
    return [e.text for e in sim.vehicle.events]


def _cmd(sim: Simulation, command: int, *params: float) -> tuple[int, str]:
    server = SimpleNamespace(sim=sim, home=Home())
    full = tuple(params) + (math.nan,) * (7 - len(params))
    return handle_command(server, None, Command(command, full, 255, 190))


def test_corner_speed_is_pxs_turn_speed():
    """√(MPC_XY_TRAJ_P·a·R·tan(α/2)): a right angle at R = 2 m, a = 3 m/s² → 1.73 m/s;
    straight on → cruise; turning back → 0; capped by stopping at the next waypoint."""
    assert corner_speed((0, 0), (10, 0), (10, 10), 2.0, 3.0, 0.5, 5.0) == \
        pytest.approx(math.sqrt(3.0))
    assert corner_speed((0, 0), (10, 0), (20, 0), 2.0, 3.0, 0.5, 5.0) == 5.0
    assert corner_speed((0, 0), (10, 0), (0, 0), 2.0, 3.0, 0.5, 5.0) == pytest.approx(0.0)
    assert corner_speed((0, 0), (10, 0), (10.1, 0), 2.0, 3.0, 0.5, 5.0) == \
        pytest.approx(math.sqrt(2 * 3.0 * 0.1))


def _hover(t_s: float, pos: tuple[float, float, float]) -> NavState:
    return NavState(t_s, pos, (0.0, 0.0, 0.0), 0.0, True, 1.0)


def test_the_leg_reference_accelerates_cruises_and_stops_at_the_leg_end():
    """Followed exactly, the reference leaves at MPC_ACC_HOR, cruises at the cruise speed
    and stops at the end of the leg, within acceptance."""
    p, ref = VehicleParams(), LegReference()
    ref.reset(_hover(0.0, (0.0, 0.0, -5.0)))
    ref.set_leg((0.0, 0.0, -5.0), (30.0, 0.0, -5.0), 0.0, p.NAV_ACC_RAD, p.MPC_XY_CRUISE,
                p.MPC_Z_VEL_MAX_UP, p.MPC_Z_VEL_MAX_DN)
    assert ref.direction == (1.0, 0.0, 0.0) and ref.length_m == 30.0
    speeds, accs, dt = [], [], 0.004
    for k in range(1, round(20.0 / dt) + 1):
        sp = ref.advance(ref.pos_ned_m, ref.tick_dt(k * dt), p)
        speeds.append(math.hypot(*sp.vel_ned_m_s[:2]))
        accs.append(math.hypot(*sp.acc_ned_m_s2[:2]))
    assert max(accs) <= p.MPC_ACC_HOR + 1e-9
    assert p.MPC_XY_CRUISE - 0.01 < max(speeds) <= p.MPC_XY_CRUISE + 1e-9
    assert speeds[-1] < 0.01 and abs(ref.pos_ned_m[0] - 30.0) < 0.05
    assert ref.arrived(ref.pos_ned_m, p.NAV_MC_ALT_RAD)


def test_the_leg_reference_waits_for_a_vehicle_that_does_not_follow():
    """PX4's time stretch: a vehicle that stays put holds the reference near ERR_MAX_M."""
    p, ref = VehicleParams(), LegReference()
    here = (0.0, 0.0, -5.0)
    ref.reset(_hover(0.0, here))
    ref.set_leg(here, (30.0, 0.0, -5.0), 0.0, p.NAV_ACC_RAD, p.MPC_XY_CRUISE,
                p.MPC_Z_VEL_MAX_UP, p.MPC_Z_VEL_MAX_DN)
    for k in range(1, 2501):
        sp = ref.advance(here, ref.tick_dt(k * 0.004), p)
    assert ERR_MAX_M - 0.5 < ref.pos_ned_m[0] < ERR_MAX_M + 1.0
    assert math.hypot(*sp.vel_ned_m_s) < 1e-6


class _Host:
    """The least a navigator needs (``NavigatorHost``), with what it asks kept."""

    def __init__(self) -> None:
        self.params = VehicleParams()
        self.landed = False
        self.home_ned_m = (0.0, 0.0, 0.0)
        self.ground_d_m = 0.0
        self.events: list[str] = []
        self.modes: list[tuple[FlightMode, str]] = []

    def event(self, text: str, severity: str = "info") -> None:
        self.events.append(text)

    def request_mode(self, mode: FlightMode, why: str) -> None:
        self.modes.append((mode, why))


def test_the_navigator_flies_for_any_host_and_asks_it_for_rtl():
    """The navigator knows its vehicle only through NavigatorHost: hovering at the only
    waypoint, one tick reaches it and the RTL item asks the host for AUTO.RTL."""
    host = _Host()
    nav = Navigator(host)
    nav.load_mission((NavItem(0, WP, (10.0, 0.0, -5.0)), NavItem(1, RTL, None)))
    assert nav.mission_state is MissionState.NOT_STARTED and nav.mission_seq == 0
    sp = nav.mission_setpoint(_hover(0.0, (10.0, 0.0, -5.0)))
    assert sp.pos_ned_m == (10.0, 0.0, -5.0)
    assert nav.reached == [0, 1] and nav.mission_state is MissionState.COMPLETE
    assert host.modes == [(FlightMode.RTL, "mission item")]
    assert host.events == ["mission started", "reached waypoint 0", "mission: return to launch"]


def test_square_mission_from_the_ground_to_landed_and_disarmed():
    """TAKEOFF from the ground, a 12 m square at MPC_XY_CRUISE, LAND: every item reached
    in order within its acceptance radius, cruise speed respected, slowing at each corner,
    heading along the leg, disarmed on the ground where the mission ends."""
    sim = _ready()
    v, p = sim.vehicle, sim.vehicle.params
    side, d = 12.0, -5.0
    corners = [(side, 0.0), (side, side), (0.0, side), (0.0, 0.0)]
    items = (NavItem(0, TAKEOFF, (0.0, 0.0, d)),
             *(NavItem(k + 1, WP, (n, e, d)) for k, (n, e) in enumerate(corners)),
             NavItem(5, LAND, None))
    v.load_mission(items, mission_id=7)
    assert v.mission_state is MissionState.NOT_STARTED
    assert v.arm().accepted and v.set_mode(FlightMode.MISSION).accepted
    reach_pos: dict[int, tuple] = {}
    samples = []
    landed_states = []   # EXTENDED_SYS_STATE's, in the order they change
    t0 = sim.t_s
    while v.status.armed and sim.t_s - t0 < 45.0:
        sim.run_for(0.02)
        state = extended_sys_state(SimpleNamespace(sim=sim)).landed_state
        if not landed_states or landed_states[-1] != state:
            landed_states.append(state)
        tr = sim.truth()
        samples.append((sim.t_s, tr.pos_ned_m, math.hypot(*tr.vel_ned_m_s[:2]),
                        sim.estimate().psi_rad))
        for seq in v.reached:
            reach_pos.setdefault(seq, tr.pos_ned_m)
    assert not v.status.armed and v.status.landed
    assert v.reached == [0, 1, 2, 3, 4, 5]
    assert landed_states == [m.MAV_LANDED_STATE_TAKEOFF, m.MAV_LANDED_STATE_IN_AIR,
                             m.MAV_LANDED_STATE_LANDING, m.MAV_LANDED_STATE_ON_GROUND]
    assert v.mission_state is MissionState.COMPLETE and v.status.mode is FlightMode.MISSION
    for k, (n, e) in enumerate(corners, 1):
        pos = reach_pos[k]
        assert math.hypot(pos[0] - n, pos[1] - e) < p.NAV_ACC_RAD + 0.1
        assert abs(pos[2] - d) < p.NAV_MC_ALT_RAD + 0.1
    assert reach_pos[0][2] < d + p.NAV_MC_ALT_RAD + 0.1       # the takeoff climbed
    speeds = [s for _, _, s, _ in samples]
    print(f"square: max speed {max(speeds):.2f} m/s, flight {samples[-1][0] - t0:.1f} s")
    assert p.MPC_XY_CRUISE - 0.3 < max(speeds) < p.MPC_XY_CRUISE + 0.4
    for n, e in corners[:3]:   # slower near each turn than on the legs
        near = [s for _, pos, s, _ in samples if math.hypot(pos[0] - n, pos[1] - e) < 2.5]
        assert near and min(near) < 0.5 * p.MPC_XY_CRUISE
    mid_east = [yaw for _, pos, s, yaw in samples
                if abs(pos[0] - side) < 0.5 and 5.0 < pos[1] < 7.0]
    assert mid_east and all(abs(math.remainder(y - math.pi / 2, 2 * math.pi)) < 0.15
                            for y in mid_east)
    final = sim.truth().pos_ned_m
    assert math.hypot(final[0], final[1]) < 0.5 and final[2] == 0.0
    texts = _texts(sim)
    for text in ("mission started", "reached waypoint 3", "mission finished",
                 "landed: auto-disarmed"):
        assert text in texts


def _leg_speeds(samples, lo_n, hi_n, lo_e, hi_e) -> float:
    return max(s for _, pos, s, _, _ in samples
               if lo_n <= pos[0] <= hi_n and lo_e <= pos[1] <= hi_e)


def test_do_change_speed_changes_the_cruise_speed_from_there_on():
    sim = _ready(seed=2)
    v = sim.vehicle
    d = -3.0
    v.load_mission((NavItem(0, TAKEOFF, (0.0, 0.0, d)),
                    NavItem(1, WP, (15.0, 0.0, d)),
                    NavItem(2, SPEED, speed_m_s=2.0),
                    NavItem(3, WP, (15.0, 12.0, d)),
                    NavItem(4, SPEED, speed_m_s=-1.0),          # back to MPC_XY_CRUISE
                    NavItem(5, WP, (0.0, 12.0, d))), mission_id=1)
    assert v.arm().accepted and v.set_mode(FlightMode.MISSION).accepted
    samples = _fly(sim, lambda s: s.vehicle.mission_state is MissionState.COMPLETE, 40.0)
    fast = _leg_speeds(samples, 3.0, 12.0, -1.0, 1.0)
    slow = _leg_speeds(samples, 14.0, 16.0, 3.0, 9.0)
    again = _leg_speeds(samples, 3.0, 12.0, 11.0, 13.0)
    print(f"legs: {fast:.2f}, {slow:.2f} (DO_CHANGE_SPEED 2), {again:.2f} m/s (-1)")
    assert 4.7 < fast < 5.4 and 1.8 < slow < 2.3 and 4.7 < again < 5.4
    assert v.reached == [0, 1, 2, 3, 4, 5]
    assert "cruise speed 2 m/s" in _texts(sim)


def test_pause_in_hold_and_resume_at_the_current_item():
    sim = _ready(seed=3)
    v = sim.vehicle
    d = -3.0
    v.load_mission((NavItem(0, TAKEOFF, (0.0, 0.0, d)),
                    NavItem(1, WP, (20.0, 0.0, d)),
                    NavItem(2, WP, (20.0, 3.0, d))), mission_id=1)
    assert v.arm().accepted and v.set_mode(FlightMode.MISSION).accepted
    _fly(sim, lambda s: s.truth().pos_ned_m[0] > 6.0, 20.0)
    est = sim.estimate()
    assert v.set_mode(FlightMode.HOLD).accepted
    assert v.mission_state is MissionState.PAUSED and v.mission_seq == 1
    # HOLD at speed brakes along the leg at MPC_ACC_HOR and holds where it stops, as PX4
    # does: never back toward where the switch happened.
    speed = math.hypot(*est.vel_ned_m_s[:2])
    assert speed > 3.0
    stop_n = est.pos_ned_m[0] + speed * speed / (2 * v.params.MPC_ACC_HOR)
    track = []
    end = sim.t_s + 6.0
    while sim.t_s < end:
        sim.run_for(0.02)
        track.append(sim.truth().pos_ned_m[0])
    held = sim.truth().pos_ned_m
    assert abs(held[0] - stop_n) < 0.6 and v.mission_seq == 1
    assert max(track) - held[0] < 0.3       # no overshoot flown back
    assert v.set_mode(FlightMode.MISSION).accepted
    sim.run_for(0.02)
    assert v.mission_state is MissionState.ACTIVE and "mission resumed at item 1" in _texts(sim)
    _fly(sim, lambda s: s.vehicle.mission_state is MissionState.COMPLETE, 20.0)
    assert v.reached == [0, 1, 2]
    sim.run_for(3.0)   # complete without LAND: holds at the last waypoint, in Mission
    assert math.dist(sim.truth().pos_ned_m, (20.0, 3.0, d)) < 0.3
    assert v.status.mode is FlightMode.MISSION and v.status.armed


def test_rtl_item_returns_home_climbs_and_lands_disarmed():
    """A mission ending in RTL: AUTO.RTL climbs to RTL_RETURN_ALT, flies home, descends
    to RTL_DESCEND_ALT, lands at home and disarms (small altitudes to keep it short)."""
    sim = _ready(seed=4)
    v, p = sim.vehicle, sim.vehicle.params
    p.RTL_RETURN_ALT, p.RTL_DESCEND_ALT = 6.0, 4.0
    v.load_mission((NavItem(0, TAKEOFF, (0.0, 0.0, -3.0)),
                    NavItem(1, WP, (15.0, 6.0, -3.0)),
                    NavItem(2, RTL)), mission_id=1)
    assert v.arm().accepted and v.set_mode(FlightMode.MISSION).accepted
    home = v.home_ned_m
    _fly(sim, lambda s: s.vehicle.status.mode is FlightMode.RTL, 20.0)
    assert v.reached == [0, 1, 2] and v.mission_state is MissionState.COMPLETE
    samples = _fly(sim, lambda s: not s.vehicle.status.armed, 40.0)
    top = min(pos[2] for _, pos, _, _, _ in samples)
    final = sim.truth().pos_ned_m
    print(f"RTL: highest {-top:.2f} m, landed {math.hypot(final[0], final[1]):.2f} m "
          "from home")
    assert abs(-top - p.RTL_RETURN_ALT) < 0.5
    assert math.hypot(final[0] - home[0], final[1] - home[1]) < 0.5 and final[2] == 0.0
    assert v.status.mode is FlightMode.RTL and v.status.landed
    texts = _texts(sim)
    assert "RTL: return at 6.0 m" in texts and "RTL: landing" in texts
    assert "landed: auto-disarmed" in texts
    assert "arming refused in AUTO.RTL" in v.arm().reason     # PX4 prevents it


def test_mission_commands_and_their_refusals():
    """MISSION_START, DO_SET_MODE AUTO.MISSION / AUTO.RTL, DO_SET_MISSION_CURRENT and
    NAV_RETURN_TO_LAUNCH through the command handler, as a ground station sends them."""
    sim = _ready(seed=5)
    v = sim.vehicle
    res, why = _cmd(sim, m.MAV_CMD_MISSION_START, 0, 0)
    assert res == DENIED and "no valid mission" in why
    res, why = _cmd(sim, m.MAV_CMD_DO_SET_MODE, 1, 4, 4)
    assert res == TEMPORARILY_REJECTED and "no mission uploaded" in why
    v.load_mission((NavItem(0, TAKEOFF, (0.0, 0.0, -3.0)),
                    NavItem(1, WP, (4.0, 0.0, -3.0))), mission_id=3)
    res, why = _cmd(sim, m.MAV_CMD_DO_SET_MISSION_CURRENT, 9)
    assert res == DENIED and "no mission item 9" in why
    assert _cmd(sim, m.MAV_CMD_DO_SET_MISSION_CURRENT, math.nan)[0] == DENIED
    assert _cmd(sim, m.MAV_CMD_DO_SET_MISSION_CURRENT, 1)[0] == ACCEPTED
    assert v.mission_seq == 1
    res, why = _cmd(sim, m.MAV_CMD_MISSION_START, 5, 0)
    assert res == DENIED and "no mission item 5" in why and not v.status.armed
    # MISSION_START from item 0 on the ground, disarmed: Mission mode, armed (PX4), takeoff.
    assert _cmd(sim, m.MAV_CMD_MISSION_START, 0, 1) == (ACCEPTED, "")
    assert v.status.armed and v.status.mode is FlightMode.MISSION and v.mission_seq == 0
    sim.run_for(2.0)
    assert sim.truth().pos_ned_m[2] < -1.0
    assert _cmd(sim, m.MAV_CMD_NAV_RETURN_TO_LAUNCH) == (ACCEPTED, "")
    assert v.status.mode is FlightMode.RTL and v.mission_state is MissionState.PAUSED
    assert _cmd(sim, m.MAV_CMD_DO_SET_MODE, 129, 4, 4) == (ACCEPTED, "")
    assert v.status.mode is FlightMode.MISSION
    assert _cmd(sim, m.MAV_CMD_DO_SET_MODE, 1, 4, 5) == (ACCEPTED, "")
    assert v.status.mode is FlightMode.RTL


def test_mavsdk_arm_then_mission_mode_on_the_ground_takes_off():
    """MAVSDK's ``action.arm()`` then ``mission.start_mission()`` (DO_SET_MODE 4/4):
    landed and armed in Mission mode, the vehicle takes off (PX4's vertical takeoff
    before the first waypoint: here there is no TAKEOFF item at all)."""
    sim = _ready(seed=6)
    v = sim.vehicle
    v.load_mission((NavItem(0, WP, (3.0, 0.0, -4.0)),), mission_id=1)
    assert _cmd(sim, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == (ACCEPTED, "")
    assert _cmd(sim, m.MAV_CMD_DO_SET_MODE, 129, 4, 4) == (ACCEPTED, "")
    _fly(sim, lambda s: s.vehicle.mission_state is MissionState.COMPLETE, 15.0)
    assert v.reached == [0] and "takeoff to 4.0 m" in _texts(sim)
    # Disarmed, Mission mode can be selected (PX4 allows it); arming then starts it.
    sim2 = _ready(seed=7)
    sim2.vehicle.load_mission((NavItem(0, TAKEOFF, (0.0, 0.0, -2.0)),), mission_id=1)
    assert sim2.vehicle.set_mode(FlightMode.MISSION).accepted
    sim2.run_for(1.0)
    assert sim2.vehicle.mission_state is MissionState.NOT_STARTED
    assert sim2.vehicle.arm().accepted
    _fly(sim2, lambda s: s.vehicle.mission_state is MissionState.COMPLETE, 10.0)


def test_mission_and_geofence_parameters_are_listed_and_settable():
    sim = Simulation(SimConfig(seed=1))
    table = build_param_table(SimpleNamespace(sim=sim, system_id=1,
                                              config=SimpleNamespace(speedup=1.0)))
    for name in ("MPC_XY_CRUISE", "MPC_XY_VEL_MAX", "MPC_ACC_HOR", "MPC_Z_VEL_MAX_UP",
                 "MPC_Z_VEL_MAX_DN",
                 "NAV_ACC_RAD", "RTL_RETURN_ALT", "RTL_DESCEND_ALT", "RTL_LAND_DELAY",
                 "GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST"):
        assert table.index_of(name) is not None, name
    assert table.set("MPC_XY_CRUISE", 8.0) is None and sim.vehicle.params.MPC_XY_CRUISE == 8.0
    assert table.set("MPC_XY_VEL_MAX", 6.0) is None   # caps the cruise (PX4: every mode)
    assert sim.vehicle.navigator.cruise_m_s() == 6.0
    assert table.set("GF_ACTION", 3) is None and sim.vehicle.params.GF_ACTION == 3
    assert "outside" in table.set("GF_ACTION", 6)
    _, _, kind, _, _ = table.wire_value(table.index_of("GF_ACTION"))
    assert kind == 6   # INT32, as PX4's enum
