"""The paper's saturated autopilot (Eq. 27-32) on the Eq. 2 rigid body.

These tests close the loop on the true state to isolate the controller; the vehicle
itself flies on the EKF (tests/test_simulation.py).
"""

import math
from dataclasses import replace

import pytest

from sim.airframe import airframe
from sim.autopilot import (
    PARAMS,
    Autopilot,
    AutopilotGains,
    AutopilotInput,
    closed_loop_poles,
    sat,
    tuning,
    wrap_pi,
)
from sim.dynamics import RigidBody, RigidBodyState
from sim.motors import mix
from sim.setpoint import Setpoint

AF = airframe("iris")


def test_linearised_closed_loop_poles_are_stable_and_real():
    poles = closed_loop_poles(AutopilotGains())
    for channel, ps in poles.items():
        print(channel, [f"{complex(p).real:.2f}{complex(p).imag:+.2f}j" for p in ps])
        assert all(complex(p).real < -1.0 for p in ps), channel
        # Real poles: no overshoot in the linear range.
        assert all(abs(complex(p).imag) < 1e-6 for p in ps), channel


def _fly(sp: Setpoint, seconds: float, state: RigidBodyState):
    body = RigidBody(AF, state)
    ap = Autopilot(AF)
    hover = AF.weight_n / 4
    body.motors.f1 = body.motors.f2 = body.motors.f3 = body.motors.f4 = hover
    cmd = (hover,) * 4
    log = []
    for k in range(round(seconds * 500)):
        s = body.state
        if k % 2 == 0:
            out = ap.update(sp, AutopilotInput((s.n, s.e, s.d), (s.vn, s.ve, s.vd), s.psi,
                                               s.theta, s.phi, s.psi_dot, s.theta_dot,
                                               s.phi_dot))
            cmd = mix(AF, out.thrust_n, out.tau_psi_nm, out.tau_theta_nm, out.tau_phi_nm)
        body.step(cmd, 1 / 500)
        log.append((s.n, s.e, s.d, s.psi, max(abs(s.theta), abs(s.phi)), math.hypot(s.vn, s.ve)))
    return log


@pytest.mark.parametrize("heading", [0.0, 1.0, -2.5, 7.0])
def test_step_responses_settle_without_overshoot(heading):
    """1 m steps north and east and 1 m up, at several headings: overshoot < 2 %."""
    start = RigidBodyState(d=-5.0, psi=heading, on_ground=False)
    log = _fly(Setpoint(pos_ned_m=(1.0, 1.0, -6.0), yaw_rad=heading), 8.0, start)
    n = [r[0] for r in log]
    e = [r[1] for r in log]
    d = [r[2] for r in log]
    assert max(n) < 1.02 and max(e) < 1.02 and min(d) > -6.02
    assert abs(n[-1] - 1.0) < 0.01 and abs(e[-1] - 1.0) < 0.01 and abs(d[-1] + 6.0) < 0.01
    assert abs(wrap_pi(log[-1][3] - heading)) < 1e-3


def test_yaw_error_is_wrapped():
    """A 1080° reference at heading 0 is no error at all (headings are not wrapped)."""
    log = _fly(Setpoint(pos_ned_m=(0.0, 0.0, -5.0), yaw_rad=6 * math.pi), 2.0,
               RigidBodyState(d=-5.0, on_ground=False))
    assert max(abs(r[3]) for r in log) < 1e-6


def test_large_step_is_bounded_by_the_saturations():
    """20 m away with a 90° turn: the saturations cap tilt and speed; no overshoot, no flip.

    (Before the bounds obeyed the nested-saturation condition, a 10 m step flipped it.)
    """
    log = _fly(Setpoint(pos_ned_m=(20.0, 0.0, -5.0), yaw_rad=math.pi / 2), 40.0,
               RigidBodyState(d=-5.0, on_ground=False))
    north = [r[0] for r in log]
    tilt = [r[4] for r in log]
    speed = [r[5] for r in log]
    assert abs(north[-1] - 20.0) < 0.05
    assert max(north) < 20.2
    assert max(tilt) < math.radians(40.0)
    assert max(speed) < 1.2  # cruise near σ_2 / K1 ≈ 0.53 m/s (plus drag, coupling)
    assert abs(log[-1][2] + 5.0) < 0.05


def test_saturation_and_gain_ranges():
    assert sat(5.0, 2.0) == 2.0 and sat(-5.0, 2.0) == -2.0 and sat(1.0, 2.0) == 1.0
    gains = AutopilotGains()
    gains.set("k_z1", 4.0)
    assert gains.k_z1 == 4.0
    with pytest.raises(ValueError, match="k_z1 must be in"):
        gains.set("k_z1", float("nan"))
    with pytest.raises(ValueError, match="unknown autopilot parameter"):
        gains.set("nope", 1.0)
    assert set(PARAMS) == set(gains.as_dict())


def test_setpoint_validation():
    assert Setpoint(pos_ned_m=(0.0, 0.0, -1.0)).validate() is None
    assert "pos_ned_m" in Setpoint(pos_ned_m=(0.0, float("nan"), -1.0)).validate()
    assert "yaw_rad" in Setpoint(vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rad=float("inf")).validate()
    assert "no field" in Setpoint().validate()


# -- the PX4-like tuning (px4_sih) ------------------------------------------------------------

def test_each_airframe_flies_its_own_tuning_and_px4_sih_is_px4s_cascade():
    """``px4_sih`` flies PX4's position/velocity/attitude gains (cascade_gains: K2/K1 the
    position gain, g·K1/K4 the velocity gain, K4/K3 the attitude gain), PX4's
    integrators, and no drag feed-forward; iris keeps the pole placement; a vehicle's
    gains are its own copy."""
    g = 9.80665
    assert Autopilot(AF).gains == AutopilotGains()
    px4 = Autopilot(airframe("px4_sih")).gains
    assert px4 == tuning("px4_sih") and px4 is not tuning("px4_sih")
    for axis in ("phi", "theta"):
        k1, k2, k3, k4 = (getattr(px4, f"k_{axis}{n}") for n in (1, 2, 3, 4))
        assert k2 / k1 == pytest.approx(0.95)          # MPC_XY_P
        assert g * k1 / k4 == pytest.approx(1.8)       # MPC_XY_VEL_P_ACC
        assert k4 / k3 == pytest.approx(4.0)           # MC_ROLL_P, MC_PITCH_P
    assert (px4.drag_ff, px4.k_i, px4.k_zi, px4.k_d) == (0.0, 0.4, 2.0, 0.2)
    assert (px4.k_z1, px4.k_z2) == (4.0, 4.0)          # MPC_Z_VEL_P_ACC, x MPC_Z_P
    assert math.degrees(px4.tilt_max_rad) == pytest.approx(45.0)
    px4.set("k_i", 0.0)
    assert tuning("px4_sih").k_i == 0.4


def _cruise(gains: AutopilotGains, seconds: float, speed: float = 2.0):
    """px4_sih (drag 1 N per m/s on 1 kg) flying north at ``speed`` along a reference
    that moves at it (no acceleration feed-forward needed): the position error every
    simulated second, closed on the true state."""
    af = airframe("px4_sih")
    body = RigidBody(af, RigidBodyState(d=-5.0, vn=speed, on_ground=False))
    ap = Autopilot(af, gains, dt_s=1 / 250)
    tilt = math.atan(speed * af.drag_n_per_m_s / af.mass_kg / 9.80665)   # steady cruise
    body.state.theta = -tilt
    hover = af.weight_n / math.cos(tilt) / 4
    body.motors.f1 = body.motors.f2 = body.motors.f3 = body.motors.f4 = hover
    cmd, errors = (hover,) * 4, []
    for k in range(round(seconds * 500)):
        s, t = body.state, k / 500
        if k % 2 == 0:
            sp = Setpoint(pos_ned_m=(speed * t, 0.0, -5.0), vel_ned_m_s=(speed, 0.0, 0.0),
                          acc_ned_m_s2=(0.0, 0.0, 0.0), yaw_rad=0.0)
            out = ap.update(sp, AutopilotInput((s.n, s.e, s.d), (s.vn, s.ve, s.vd), s.psi,
                                               s.theta, s.phi, s.psi_dot, s.theta_dot,
                                               s.phi_dot))
            cmd = mix(af, out.thrust_n, out.tau_psi_nm, out.tau_theta_nm, out.tau_phi_nm)
        body.step(cmd, 1 / 500)
        if k % 500 == 0:
            errors.append(s.n - speed * t)
    return errors, ap


def test_without_the_drag_feed_forward_the_loops_lag_and_the_integrator_catches_up():
    """The drag px4_sih's autopilot does not feed forward (c/m·v = 2 m/s² at 2 m/s) is
    held, without the integrator, by a lag of K4·c/(m·g·K2) × speed (Eq. 31 at rest:
    K2·e = −K4·Δφ, g·Δφ = c/m·v); the velocity integrator then carries it (PX4's) and the
    lag goes; knowing the drag (drag_ff = 1), the vehicle flies on the reference."""
    gains = tuning("px4_sih")
    no_integrator = replace(gains, k_i=0.0, k_zi=0.0)
    lag, _ = _cruise(no_integrator, 12.0)
    expected = gains.k_theta4 * 1.0 / (9.80665 * gains.k_theta2) * 2.0
    assert lag[-1] == pytest.approx(-expected, rel=0.05)        # behind, 1.2 m
    caught, ap = _cruise(gains, 40.0)
    assert abs(caught[-1]) < 0.05 * expected
    assert ap.integral_ned_m_s2[0] == pytest.approx(2.0, rel=0.05)   # the drag, c/m·v
    ap.reset_integrators()
    assert ap.integral_ned_m_s2 == (0.0, 0.0, 0.0)
    known, _ = _cruise(replace(no_integrator, drag_ff=1.0), 12.0)
    assert max(abs(e) for e in known) < 0.02
