"""The rigid body of Eq. 2, rotated by the heading, in NED (z down), SI units.

Translational (Eq. 2a-2c with R = Rz(ψ)·Rx(φ)·Ry(θ), see ``sim.attitude``)::

    m p̈ = R·[0, 0, −u]ᵀ + m g e_z − c (ṗ − w)
        = Rz(ψ)·[−u sin θ, u cos θ sin φ, −u cos θ cos φ]ᵀ + m g e_z − c (ṗ − w)

Rotational (Eq. 2d-2f): ψ̈ = τ_ψ / I_zz, θ̈ = τ_θ / I_yy, φ̈ = τ_φ / I_xx.

Integration over one fixed physics step h (default 1/500 s) with the motor commands
held: the motors' first-order lag and the angular subsystem are linear with constant
inputs, so both are integrated exactly (closed form); the translational dynamics, which
depend nonlinearly on the attitude, use classical RK4 — evaluated at t, t + h/2 and
t + h, where the attitude is known exactly. All state is plain floats: the step is the
simulator's hot loop.

Ground: the ground is the plane d = 0 (home altitude). A body on it cannot sink,
and while its thrust is below its weight it rests: no velocity, not spinning, and
levelled by its landing gear with the time constant ``LEVEL_TIME_CONSTANT_S``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.airframe import Airframe
from sim.attitude import body_rates_from_trig, rotation_from_trig
from sim.motors import MotorState, forces
from sim.truth import GRAVITY_M_S2, KinematicTruth

#: how fast a body resting on the ground is brought level (s): a touchdown's tilt goes
#: in a few of these, at rates the gyroscope measures
LEVEL_TIME_CONSTANT_S = 0.05


@dataclass
class RigidBodyState:
    """Truth state. NED position (m) and velocity (m/s); paper Euler angles (rad) and
    their rates (rad/s); motor thrusts; ``on_ground`` when resting on d = 0."""

    n: float = 0.0
    e: float = 0.0
    d: float = 0.0
    vn: float = 0.0
    ve: float = 0.0
    vd: float = 0.0
    psi: float = 0.0
    theta: float = 0.0
    phi: float = 0.0
    psi_dot: float = 0.0
    theta_dot: float = 0.0
    phi_dot: float = 0.0
    an: float = 0.0
    ae: float = 0.0
    ad: float = 0.0
    on_ground: bool = True


@dataclass
class Wind:
    """Air velocity in NED (m/s): steady part plus a first-order (Gauss-Markov) gust."""

    steady_n: float = 0.0
    steady_e: float = 0.0
    steady_d: float = 0.0
    gust_n: float = 0.0
    gust_e: float = 0.0
    gust_d: float = 0.0

    @property
    def velocity(self) -> tuple[float, float, float]:
        return (self.steady_n + self.gust_n, self.steady_e + self.gust_e,
                self.steady_d + self.gust_d)


def _thrust_accel(k: float, psi: float, theta: float, phi: float) -> tuple[float, float, float]:
    """R·[0, 0, −u]/m + g e_z with k = −u/m: the third column of R scaled by k, plus gravity."""
    cps, sps = math.cos(psi), math.sin(psi)
    cth, sth = math.cos(theta), math.sin(theta)
    cph, sph = math.cos(phi), math.sin(phi)
    return (k * (cps * sth + sps * sph * cth), k * (sps * sth - cps * sph * cth),
            k * cph * cth + GRAVITY_M_S2)


def _rk4_drag_coefficients(kd: float, h: float) -> tuple[float, ...]:
    """RK4 on p' = v, v' = a(t) − kd (v − w) over one step h, as the linear map it is.

    With u = v − w and the thrust acceleration known at t, t + h/2 and t + h (a0, ah, a1),
    the stages k1 = a0 − kd u, k2 = ah − kd (u + h/2 k1), k3 = ah − kd (u + h/2 k2) and
    k4 = a1 − kd (u + h k3) give v(t + h) = v + h/6 (k1 + 2 k2 + 2 k3 + k4) and
    p(t + h) = p + h v + h²/6 (k1 + k2 + k3): both linear in (u, a0, ah, a1). Their
    coefficients (the stages applied to each unit input) depend only on kd and h, so they
    are computed once per step size; per axis a step then takes 9 products instead of the
    stages' 13, the same RK4 up to rounding.

    Returns (cv_u, cv_a0, cv_ah, cv_a1, cp_u, cp_a0, cp_ah); p has no a1 term.
    """
    hh = 0.5 * h

    def stages(u: float, a0: float, ah: float, a1: float) -> tuple[float, float]:
        k1 = a0 - kd * u
        k2 = ah - kd * (u + hh * k1)
        k3 = ah - kd * (u + hh * k2)
        k4 = a1 - kd * (u + h * k3)
        return h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), h * h / 6.0 * (k1 + k2 + k3)

    (cv_u, cp_u), (cv_a0, cp_a0), (cv_ah, cp_ah), (cv_a1, _) = (
        stages(1.0, 0.0, 0.0, 0.0), stages(0.0, 1.0, 0.0, 0.0), stages(0.0, 0.0, 1.0, 0.0),
        stages(0.0, 0.0, 0.0, 1.0))
    return cv_u, cv_a0, cv_ah, cv_a1, cp_u, cp_a0, cp_ah


class RigidBody:
    """Eq. 2 with the motor layer; ``step(cmd, h)`` advances one physics step."""

    def __init__(self, af: Airframe, state: RigidBodyState | None = None) -> None:
        self.af = af
        self.state = state or RigidBodyState()
        self.motors = MotorState()
        self.wind = Wind()
        self._consts_key: tuple | None = None
        self._step_consts = (0.0,) * 5
        self._rk4_coef = (0.0,) * 7
        # Acceleration at the end of the last step, reused by the next one; keyed on the
        # values it is a function of, so a state changed from outside just misses.
        self._a_end_key: tuple | None = None
        self._a_end = (0.0, 0.0, 0.0)

    def step(self, cmd: tuple[float, float, float, float], h: float) -> None:
        af, s, mo = self.af, self.state, self.motors
        if self._consts_key != (h, af):
            self._cache_step(h)
        decay, half, g1, q1, q_half = self._step_consts
        c1, c2, c3, c4 = cmd
        # Thrust and torques now and commanded (exact under the first-order lag).
        u0, tp0, tt0, tf0 = forces(af, mo.f1, mo.f2, mo.f3, mo.f4)
        uc, tpc, ttc, tfc = forces(af, c1, c2, c3, c4)
        u_half = uc + (u0 - uc) * half
        f1 = c1 + (mo.f1 - c1) * decay
        f2 = c2 + (mo.f2 - c2) * decay
        f3 = c3 + (mo.f3 - c3) * decay
        f4 = c4 + (mo.f4 - c4) * decay
        # u(t + h) = uc + (u0 − uc) e^{−h/τm}, summed as ``forces`` sums it: bit for bit the
        # u0 of the next step, so its start-of-step acceleration is this step's a1.
        u1 = f1 + f2 + f3 + f4
        # Angular subsystem, exact: η̈(t) = (τc + (τ0 − τc) e^{−t/τm}) / I, so
        # η(t) = η + η̇ t + (τc t²/2 + (τ0 − τc) q(t)) / I and η̇(t) = η̇ + (τc t + (τ0 − τc) g(t)) / I
        # with g(t) = τm (1 − e^{−t/τm}) and q(t) = τm (t − g(t)), precomputed per h.
        hh = 0.5 * h
        c_half, c_full = 0.5 * hh * hh, 0.5 * h * h
        izz, iyy, ixx = af.izz_kg_m2, af.iyy_kg_m2, af.ixx_kg_m2
        dp, dt_, df = tp0 - tpc, tt0 - ttc, tf0 - tfc
        psi, theta, phi = s.psi, s.theta, s.phi
        psi_dot, theta_dot, phi_dot = s.psi_dot, s.theta_dot, s.phi_dot
        psi_h = psi + psi_dot * hh + (tpc * c_half + dp * q_half) / izz
        th_h = theta + theta_dot * hh + (ttc * c_half + dt_ * q_half) / iyy
        ph_h = phi + phi_dot * hh + (tfc * c_half + df * q_half) / ixx
        psi1 = psi + psi_dot * h + (tpc * c_full + dp * q1) / izz
        th1 = theta + theta_dot * h + (ttc * c_full + dt_ * q1) / iyy
        ph1 = phi + phi_dot * h + (tfc * c_full + df * q1) / ixx
        s.psi_dot = psi_dot + (tpc * h + dp * g1) / izz
        s.theta_dot = theta_dot + (ttc * h + dt_ * g1) / iyy
        s.phi_dot = phi_dot + (tfc * h + df * g1) / ixx

        m = af.mass_kg
        k0, k1 = -u0 / m, -u1 / m
        # The start of this step is the end of the last one unless something reset it
        # (a1 is a function of exactly the values in its key).
        key = (k0, psi, theta, phi)
        a0 = self._a_end if key == self._a_end_key else _thrust_accel(k0, psi, theta, phi)
        ah = _thrust_accel(-u_half / m, psi_h, th_h, ph_h)
        a1 = _thrust_accel(k1, psi1, th1, ph1)
        # RK4 per axis as its precomputed linear map (``_rk4_drag_coefficients``), written
        # out for the three axes: a helper call per axis would add its call overhead to
        # each axis's arithmetic (``benchmarks/bench_sim.py --micro``).
        kd = af.drag_n_per_m_s / m
        cv_u, cv_a0, cv_ah, cv_a1, cp_u, cp_a0, cp_ah = self._rk4_coef
        wind = self.wind
        w, v, a0_, ah_, a1_ = wind.steady_n + wind.gust_n, s.vn, a0[0], ah[0], a1[0]
        u = v - w
        s.vn = v1 = v + (cv_u * u + cv_a0 * a0_ + cv_ah * ah_ + cv_a1 * a1_)
        s.n += h * v + (cp_u * u + cp_a0 * a0_ + cp_ah * ah_)
        s.an = a1_ - kd * (v1 - w)
        w, v, a0_, ah_, a1_ = wind.steady_e + wind.gust_e, s.ve, a0[1], ah[1], a1[1]
        u = v - w
        s.ve = v1 = v + (cv_u * u + cv_a0 * a0_ + cv_ah * ah_ + cv_a1 * a1_)
        s.e += h * v + (cp_u * u + cp_a0 * a0_ + cp_ah * ah_)
        s.ae = a1_ - kd * (v1 - w)
        w, v, a0_, ah_, a1_ = wind.steady_d + wind.gust_d, s.vd, a0[2], ah[2], a1[2]
        u = v - w
        s.vd = v1 = v + (cv_u * u + cv_a0 * a0_ + cv_ah * ah_ + cv_a1 * a1_)
        s.d += h * v + (cp_u * u + cp_a0 * a0_ + cp_ah * ah_)
        s.ad = a1_ - kd * (v1 - w)
        mo.f1, mo.f2, mo.f3, mo.f4 = f1, f2, f3, f4
        s.psi, s.theta, s.phi = psi1, th1, ph1
        # Keyed on the integrated state: if ground contact changes it, the key misses.
        self._a_end_key = (k1, psi1, th1, ph1)
        self._a_end = a1
        self._ground_contact(u1, h, theta, phi)

    def _cache_step(self, h: float) -> None:
        """Per-step constants: exact motor lag and angular integration, RK4 coefficients."""
        tau_m = self.af.motor_time_constant_s
        if tau_m > 0:
            decay, half = math.exp(-h / tau_m), math.exp(-0.5 * h / tau_m)
            g1, g_half = tau_m * (1.0 - decay), tau_m * (1.0 - half)
            q1, q_half = tau_m * (h - g1), tau_m * (0.5 * h - g_half)
        else:  # no lag: the commanded torque acts at once
            decay = half = g1 = g_half = q1 = q_half = 0.0
        self._step_consts = (decay, half, g1, q1, q_half)
        self._rk4_coef = _rk4_drag_coefficients(self.af.drag_n_per_m_s / self.af.mass_kg, h)
        self._consts_key = (h, self.af)

    def _ground_contact(self, thrust: float, h: float, theta0: float, phi0: float) -> None:
        """The ground's constraint after a step of ``h`` that began at pitch ``theta0`` and
        roll ``phi0``."""
        s = self.state
        if s.d < 0.0:
            s.on_ground = False
            return
        lifting = thrust * math.cos(s.theta) * math.cos(s.phi) > self.af.weight_n
        if s.d > 0.0 or not lifting:
            s.d = 0.0
            s.vd = min(s.vd, 0.0) if lifting else 0.0
            s.ad = min(s.ad, 0.0) if lifting else 0.0
        if not lifting:
            # Resting on the ground: no sliding, no spinning, and brought level by the
            # landing gear within a few LEVEL_TIME_CONSTANT_S, at rates the gyroscope sees.
            # (Levelled in one step, the attitude would jump where no sensor sees it: an
            # estimate that had followed the gyro into a tilt would keep it, read gravity
            # as acceleration and diverge, as a vehicle hovering at its weight touches
            # down tick after tick.)
            s.on_ground = True
            s.vn = s.ve = s.vd = 0.0
            s.an = s.ae = s.ad = 0.0
            keep = math.exp(-h / LEVEL_TIME_CONSTANT_S)
            theta1, phi1 = theta0 * keep, phi0 * keep
            s.theta_dot, s.phi_dot = (theta1 - theta0) / h, (phi1 - phi0) / h
            s.theta, s.phi = theta1, phi1
            s.psi_dot = 0.0
        else:
            s.on_ground = False

    def truth(self, t_s: float) -> KinematicTruth:
        """The kinematic truth the sensors see (``sim.truth``)."""
        s = self.state
        theta, phi = s.theta, s.phi
        cth, sth, cph, sph = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
        # One set of sines and cosines for both R and the body rates.
        return KinematicTruth(
            t_s, (s.n, s.e, s.d), (s.vn, s.ve, s.vd), (s.an, s.ae, s.ad),
            rotation_from_trig(math.cos(s.psi), math.sin(s.psi), cth, sth, cph, sph),
            body_rates_from_trig(cth, sth, cph, sph, s.psi_dot, s.theta_dot, s.phi_dot))
