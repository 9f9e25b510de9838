"""The whole vehicle headless: physics + sensors + EKF + autopilot + modes.

The autopilot flies on the EKF's estimate; the truth is read only to measure errors.
"""

import math

import numpy as np
import pytest

from sim.land_detector import TRIGGER_S, LandDetector, LandState
from sim.modes import FlightMode
from sim.nav_state import NavState
from sim.setpoint import Setpoint
from sim.simulation import SimConfig, Simulation
from sim.vehicle_params import VehicleParams


def _ready(sim: Simulation, timeout_s: float = 30.0) -> None:
    assert sim.run_until(lambda s: s.estimate().healthy, timeout_s), "EKF never converged"


def _airborne(profile: str = "mocap", seed: int = 1, altitude_m: float = 2.5) -> Simulation:
    sim = Simulation(SimConfig(sensor_profile=profile, seed=seed))
    _ready(sim)
    assert sim.vehicle.arm().accepted
    assert sim.vehicle.takeoff(altitude_m).accepted
    assert sim.run_until(lambda s: s.vehicle.status.mode is FlightMode.HOLD, 20.0)
    sim.run_for(3.0)
    return sim


def test_takeoff_and_hover_holds_position_mocap():
    sim = _airborne("mocap")
    errors = []
    for _ in range(10 * 50):  # 10 s, sampled at 50 Hz
        sim.run_for(0.02)
        tr = sim.truth()
        errors.append((tr.pos_ned_m[0], tr.pos_ned_m[1], tr.pos_ned_m[2] + 2.5))
    err = np.array(errors)
    horiz = np.hypot(err[:, 0], err[:, 1])
    print(f"hover mocap: horizontal max {horiz.max() * 100:.2f} cm, vertical max "
          f"{np.abs(err[:, 2]).max() * 100:.2f} cm")
    assert horiz.max() < 0.05 and np.abs(err[:, 2]).max() < 0.05


def test_offboard_step_response_on_the_estimate():
    """A 2 m step north in OFFBOARD: settles, overshoot below 5 % (stated bound)."""
    sim = _airborne("mocap")
    start = sim.truth().pos_ned_m
    target = (start[0] + 2.0, start[1], -2.5)
    sp = Setpoint(pos_ned_m=target, yaw_rad=0.0)
    assert sim.vehicle.set_offboard_setpoint(sp, sim.t_s).accepted
    assert sim.vehicle.set_mode(FlightMode.OFFBOARD).accepted
    north = []
    for _ in range(8 * 50):
        sim.vehicle.set_offboard_setpoint(sp, sim.t_s)
        sim.run_for(0.02)
        north.append(sim.truth().pos_ned_m[0] - start[0])
    overshoot = max(north) - 2.0
    print(f"2 m step: overshoot {overshoot * 100:.1f} cm, final error "
          f"{abs(north[-1] - 2.0) * 100:.1f} cm")
    assert overshoot < 0.10 and abs(north[-1] - 2.0) < 0.05


def _fly_plan(sim: Simulation, trajectory, rate_hz: float = 50.0):
    """Stream position+velocity+acceleration+yaw+yaw-rate setpoints; return errors."""
    def setpoint(t: float) -> Setpoint:
        s = trajectory.sample(t)
        return Setpoint(tuple(s.pos_ned_m), tuple(s.vel_ned_m_s), tuple(s.acc_ned_m_s2),
                        float(s.yaw_rad), float(s.yaw_rate_rad_s))

    # Hold the start pose at rest first (its position and yaw, zero velocity, acceleration
    # and yaw rate: the t = 0 sample's feed-forward would push the vehicle off it), then
    # fly the plan on the simulation clock.
    s0 = trajectory.sample(0.0)
    sp0 = Setpoint(tuple(s0.pos_ned_m), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), float(s0.yaw_rad),
                   0.0)
    sim.vehicle.set_offboard_setpoint(sp0, sim.t_s)
    assert sim.vehicle.set_mode(FlightMode.OFFBOARD).accepted
    for _ in range(int(10 * rate_hz)):
        sim.vehicle.set_offboard_setpoint(sp0, sim.t_s)
        sim.run_for(1.0 / rate_hz)
    t0 = sim.t_s
    horiz, vert = [], []
    n_steps = int(math.ceil(trajectory.duration_s * rate_hz))
    for k in range(n_steps + 1):
        t = k / rate_hz
        sim.vehicle.set_offboard_setpoint(setpoint(t), sim.t_s)
        sim.run_for(1.0 / rate_hz)
        ref = trajectory.sample(sim.t_s - t0).pos_ned_m
        tr = sim.truth().pos_ned_m
        horiz.append(math.hypot(tr[0] - ref[0], tr[1] - ref[1]))
        vert.append(abs(tr[2] - ref[2]))
    return np.array(horiz), np.array(vert)


@pytest.mark.slow
@pytest.mark.parametrize("plan, profile, rms_bound, max_bound", [
    # Table II on gnss; on mocap it is the demo's flight, over UDP with the same bounds
    # (tests/test_bridge_flight.py).
    ("plan_2d_accurate", "gnss", 0.5, None),
    # Table III (1044 s, climbs) on mocap: 0.98 cm RMS, 3.26 cm max here (1.3 / 3.9 cm
    # over UDP at 10x), on the vehicle alone in 29-35 s (56 s in lockstep: no MAVLink
    # bytes to encode, parse and log); the bridge's flight code over MAVLink is exercised
    # in 3D by survey_3d in lockstep on both profiles (tests/test_bridge_missions.py).
    ("plan_3d_accurate", "mocap", 0.05, 0.15)])
def test_the_paper_missions_are_tracked(plan, profile, rms_bound, max_bound, request):
    """Tables II and III, planned by the accurate method (session fixtures)."""
    trajectory = request.getfixturevalue(plan).trajectory
    sim = _airborne(profile, seed=3)
    horiz, vert = _fly_plan(sim, trajectory)
    rms = float(np.sqrt(np.mean(horiz ** 2)))
    print(f"{plan} on {profile}: horizontal RMS {rms * 100:.2f} cm, max "
          f"{horiz.max() * 100:.2f} cm, vertical RMS {np.sqrt(np.mean(vert ** 2)) * 100:.2f} cm"
          f" over {trajectory.duration_s:.1f} s")
    assert rms <= rms_bound
    if max_bound is not None:
        assert horiz.max() <= max_bound
        assert vert.max() <= 0.10


def test_same_seed_same_run_bit_for_bit():
    def run(seed: int):
        sim = Simulation(SimConfig(sensor_profile="gnss", seed=seed))
        _ready(sim)
        sim.vehicle.arm()
        sim.vehicle.takeoff(2.0)
        sim.run_for(5.0)
        tr, est = sim.truth(), sim.estimate()
        return tr.pos_ned_m + tr.vel_ned_m_s + est.pos_ned_m + est.vel_ned_m_s

    a, b, c = run(11), run(11), run(12)
    assert a == b
    assert a != c


def test_offboard_loss_fails_over_to_hold_in_time():
    sim = _airborne("mocap")
    params = sim.vehicle.params
    here = sim.truth().pos_ned_m
    sp = Setpoint(pos_ned_m=here, yaw_rad=0.0)
    sim.vehicle.set_offboard_setpoint(sp, sim.t_s)
    assert sim.vehicle.set_mode(FlightMode.OFFBOARD).accepted
    for _ in range(100):
        sim.vehicle.set_offboard_setpoint(sp, sim.t_s)
        sim.run_for(0.02)
    t_last = sim.vehicle.status.last_setpoint_s
    control_period = 1.0 / sim.config.control_rate_hz
    assert sim.run_until(lambda s: s.vehicle.status.mode is FlightMode.HOLD,
                         params.COM_OF_LOSS_T + 1.0)
    elapsed = sim.t_s - t_last
    assert params.COM_OF_LOSS_T < elapsed <= params.COM_OF_LOSS_T + control_period + 1e-9
    assert sim.vehicle.status.failsafe
    assert any("failsafe" in e.text for e in sim.vehicle.events)
    sim.run_for(3.0)
    tr = sim.truth().pos_ned_m
    assert math.dist(tr, here) < 0.2  # holding where it was


def test_illegal_transitions_are_refused_with_a_reason():
    sim = Simulation(SimConfig(seed=5))
    v = sim.vehicle
    res = v.arm()
    assert not res.accepted and "estimator" in res.reason  # EKF not converged yet
    _ready(sim)
    assert "not armed" in v.takeoff().reason
    assert "no setpoint" in v.set_mode(FlightMode.OFFBOARD).reason
    assert v.land().accepted
    assert "AUTO.LAND" in v.arm().reason            # PX4 refuses arming in LAND
    assert v.set_mode(FlightMode.HOLD).accepted
    assert v.arm().accepted and v.arm().accepted    # idempotent
    assert v.takeoff(3.0).accepted
    sim.run_for(3.0)
    assert not v.status.landed
    res = v.disarm()
    assert not res.accepted and "in the air" in res.reason
    assert v.status.armed
    bad = Setpoint(pos_ned_m=(0.0, math.nan, -2.0))
    assert "non-finite" in v.set_offboard_setpoint(bad, sim.t_s).reason
    assert v.offboard_setpoint is None and v.rejected_setpoints == 1


def test_land_detects_touchdown_and_disarms():
    """Descent at MPC_LAND_SPEED, touchdown, COM_DISARM_LAND later disarmed; the
    estimate stays with the truth through the touchdown (the accelerometer sees the
    impact: an estimator that missed it went on descending through the ground)."""
    sim = _airborne("mocap")
    p = sim.vehicle.params
    assert sim.vehicle.land().accepted
    t0, worst = sim.t_s, 0.0
    budget = 2.5 / p.MPC_LAND_SPEED + 0.5 + p.COM_DISARM_LAND + 2.0
    while sim.vehicle.status.armed and sim.t_s - t0 < budget:
        sim.run_for(0.02)
        worst = max(worst, math.dist(sim.ekf.estimate().pos_ned_m, sim.truth().pos_ned_m))
    assert not sim.vehicle.status.armed, f"still armed {budget:.1f} s after LAND"
    assert worst < 0.03
    # Then Hold, as PX4 SITL (docs/px4-wire.md): armed again without a mode change.
    assert sim.vehicle.status.landed and sim.vehicle.status.mode is FlightMode.HOLD
    assert sim.truth().pos_ned_m[2] == 0.0
    texts = [e.text for e in sim.vehicle.events]
    assert "landing detected" in texts and "landed: auto-disarmed" in texts
    sim.run_for(0.5)
    assert sim.vehicle.arm().accepted


def test_the_land_detector_says_maybe_landed_then_landed_and_in_air_only_off_the_ground():
    """Landed until, armed, the vehicle leaves the ground; back on it, slow and with
    little thrust, maybe landed, and landed TRIGGER_S later; disarmed, it stays landed."""
    p, det = VehicleParams(), LandDetector()

    def at(t_s, d, vd=0.0, thrust=0.5):
        return NavState(t_s, (0.0, 0.0, d), (0.0, 0.0, vd), 0.0, True, thrust)

    assert det.update(at(0.0, 0.0), 0.0, True, p) is LandState.LANDED
    assert det.update(at(0.1, -0.1, -1.0, 1.2), 0.0, True, p) is LandState.LANDED
    assert det.update(at(0.2, -1.0, -1.0, 1.2), 0.0, True, p) is LandState.IN_AIR
    assert not det.landed
    assert det.update(at(5.0, -0.05), 0.0, True, p) is LandState.MAYBE_LANDED
    assert det.update(at(5.0 + TRIGGER_S - 0.01, -0.05), 0.0, True, p) \
        is LandState.MAYBE_LANDED
    assert det.update(at(5.0 + TRIGGER_S, -0.05), 0.0, True, p) is LandState.LANDED
    assert det.update(at(6.0, -1.0), 0.0, False, p) is LandState.LANDED   # carried, disarmed
