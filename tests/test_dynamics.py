"""Rigid body (Eq. 2), motor layer (Figure 1) and attitude conventions."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim.airframe import airframe
from sim.attitude import (
    body_rates_from_euler_rates,
    euler_from_rotation,
    euler_rates_from_body_rates,
    quat_from_rotation,
    rotation_from_euler,
    rotation_from_quat,
    zyx_from_rotation,
)
from sim.dynamics import RigidBody, RigidBodyState
from sim.motors import forces, mix
from sim.truth import GRAVITY_M_S2

AF = airframe("iris")


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_rotation_is_eq2_rotated_by_heading():
    rng = np.random.default_rng(0)
    for _ in range(200):
        psi, th, ph = rng.uniform(-3, 3), rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2)
        r = np.array(rotation_from_euler(psi, th, ph)).reshape(3, 3)
        np.testing.assert_allclose(r, _rz(psi) @ _rx(ph) @ _ry(th), atol=1e-12)
        np.testing.assert_allclose(euler_from_rotation(tuple(r.ravel())), (psi, th, ph),
                                   atol=1e-9)
        # At ψ = 0 the thrust direction is Eq. 2a-2c (with cos φ in the vertical).
        r0 = np.array(rotation_from_euler(0.0, th, ph)).reshape(3, 3)
        np.testing.assert_allclose(r0 @ [0, 0, -1], [-math.sin(th), math.cos(th) * math.sin(ph),
                                                      -math.cos(th) * math.cos(ph)], atol=1e-12)
        roll, pitch, yaw = zyx_from_rotation(tuple(r.ravel()))
        np.testing.assert_allclose(_rz(yaw) @ _ry(pitch) @ _rx(roll), r, atol=1e-9)
        np.testing.assert_allclose(rotation_from_quat(quat_from_rotation(tuple(r.ravel()))),
                                   r.ravel(), atol=1e-12)
        rates = rng.normal(size=3)
        pqr = body_rates_from_euler_rates(th, ph, *rates)
        np.testing.assert_allclose(euler_rates_from_body_rates(th, ph, *pqr), rates, atol=1e-9)
        dt = 1e-7
        r2 = np.array(rotation_from_euler(psi + rates[0] * dt, th + rates[1] * dt,
                                          ph + rates[2] * dt)).reshape(3, 3)
        w = r.T @ (r2 - r) / dt
        np.testing.assert_allclose([w[2, 1], w[0, 2], w[1, 0]], pqr, atol=1e-5)


def test_mixer_inverts_figure_1():
    u, tpsi, tth, tph = 16.0, 0.05, 0.3, -0.2
    f = mix(AF, u, tpsi, tth, tph)
    np.testing.assert_allclose(forces(AF, *f), (u, tpsi, tth, tph), atol=1e-12)
    # Front motor up pitches nose up; left motor up rolls right; 1 and 3 (CCW) yaw +.
    assert forces(AF, 1.0, 0, 0, 0)[2] > 0 and forces(AF, 0, 0, 0, 1.0)[3] > 0
    assert forces(AF, 1.0, 0, 1.0, 0)[1] > 0


def test_mixer_saturates_yaw_first_and_stays_in_limits():
    f = mix(AF, 4 * AF.motor_thrust_max_n, 5.0, 0.5, 0.0)
    assert all(0.0 <= x <= AF.motor_thrust_max_n for x in f)
    u, tpsi, tth, _ = forces(AF, *f)
    assert tpsi == pytest.approx(0.0, abs=1e-12)        # no headroom left for yaw
    assert tth == pytest.approx(0.5, rel=1e-9)          # pitch kept
    assert all(x == 0.0 for x in mix(AF, -5.0, 0.0, 0.0, 0.0))


def _reference_derivative(_t, x, cmd):
    """Eq. 2 + motor lag as an ODE, for an independent integration."""
    n, e, d, vn, ve, vd, psi, th, ph, wpsi, wth, wph, *f = x
    u, tpsi, tth, tph = forces(AF, *f)
    r = np.array(rotation_from_euler(psi, th, ph)).reshape(3, 3)
    acc = r @ [0, 0, -u] / AF.mass_kg + [0, 0, GRAVITY_M_S2] \
        - AF.drag_n_per_m_s / AF.mass_kg * np.array([vn, ve, vd])
    fdot = [(c - fi) / AF.motor_time_constant_s for c, fi in zip(cmd, f, strict=True)]
    return [vn, ve, vd, *acc, wpsi, wth, wph, tpsi / AF.izz_kg_m2, tth / AF.iyy_kg_m2,
            tph / AF.ixx_kg_m2, *fdot]


def test_step_matches_an_independent_integration_of_eq2():
    body = RigidBody(AF, RigidBodyState(d=-10.0, vn=1.0, psi=0.3, theta=0.05, phi=-0.04,
                                        on_ground=False))
    hover = AF.weight_n / 4
    body.motors.f1 = body.motors.f2 = body.motors.f3 = body.motors.f4 = hover
    cmd = (hover * 1.05, hover * 0.98, hover * 1.0, hover * 1.01)
    x0 = [0, 0, -10.0, 1.0, 0, 0, 0.3, 0.05, -0.04, 0, 0, 0, hover, hover, hover, hover]
    t_end, h = 0.5, 1 / 500
    for _ in range(round(t_end / h)):
        body.step(cmd, h)
    ref = solve_ivp(_reference_derivative, (0, t_end), x0, args=(cmd,), rtol=1e-11,
                    atol=1e-12, method="DOP853").y[:, -1]
    s = body.state
    got = [s.n, s.e, s.d, s.vn, s.ve, s.vd, s.psi, s.theta, s.phi, s.psi_dot, s.theta_dot,
           s.phi_dot, body.motors.f1, body.motors.f2, body.motors.f3, body.motors.f4]
    np.testing.assert_allclose(got, ref, atol=1e-7)


def test_ground_holds_the_vehicle_until_it_lifts():
    body = RigidBody(AF)
    for _ in range(500):
        body.step((1.0, 1.0, 1.0, 1.0), 1 / 500)  # thrust below weight
    assert body.state.d == 0.0 and body.state.on_ground and body.state.vd == 0.0
    full = (AF.motor_thrust_max_n,) * 4
    for _ in range(250):
        body.step(full, 1 / 500)
    assert body.state.d < -0.1 and not body.state.on_ground
    for _ in range(3000):
        body.step((0.0,) * 4, 1 / 500)  # motors off: falls back, does not go through
    assert body.state.d == 0.0 and body.state.on_ground


def test_truth_sample_is_consistent():
    body = RigidBody(AF, RigidBodyState(d=-3.0, theta=0.1, phi=0.05, psi_dot=0.2,
                                        on_ground=False))
    truth = body.truth(1.25)
    assert truth.t_s == 1.25 and truth.pos_ned_m == (0.0, 0.0, -3.0)
    p, q, r = truth.omega_body_rad_s
    assert (p, q, r) == pytest.approx(body_rates_from_euler_rates(0.1, 0.05, 0.2, 0, 0))


def test_a_tilted_touchdown_is_levelled_at_rates_the_gyro_sees():
    """A body resting on the ground is levelled over time, never in one step: the rates
    the truth reports account for the whole levelling, so an estimate following the
    gyro levels with it (a jump no sensor sees would leave it tilted)."""
    body = RigidBody(AF, RigidBodyState(theta=0.06, phi=-0.04))
    h, theta, phi = 1.0 / 500, 0.0, 0.0
    seen_theta, seen_phi = 0.06, -0.04
    for _ in range(250):   # 0.5 s resting on the ground, motors off
        body.step((0.0, 0.0, 0.0, 0.0), h)
        seen_theta += body.state.theta_dot * h
        seen_phi += body.state.phi_dot * h
        theta, phi = body.state.theta, body.state.phi
    assert abs(theta) < 1e-4 and abs(phi) < 1e-4          # level after ten time constants
    assert seen_theta == pytest.approx(theta, abs=1e-9)   # ... and every radian was seen
    assert seen_phi == pytest.approx(phi, abs=1e-9)
    assert body.state.on_ground and body.state.vn == body.state.ve == 0.0
