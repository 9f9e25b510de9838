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
and while its thrust is below its weight it rests: no velocity, level, not rotating.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.airframe import Airframe
from sim.attitude import body_rates_from_euler_rates, rotation_from_euler
from sim.motors import MotorState, forces
from sim.truth import GRAVITY_M_S2, KinematicTruth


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


def _thrust_accel(af: Airframe, u: float, psi: float, theta: float,
                  phi: float) -> tuple[float, float, float]:
    # (Cached across steps by RigidBody.step: a step starts where the last one ended.)
    """R·[0, 0, −u]/m + g e_z: the third column of R scaled by −u/m, plus gravity."""
    cps, sps = math.cos(psi), math.sin(psi)
    cth, sth = math.cos(theta), math.sin(theta)
    cph, sph = math.cos(phi), math.sin(phi)
    k = -u / af.mass_kg
    return (k * (cps * sth + sps * sph * cth), k * (sps * sth - cps * sph * cth),
            k * cph * cth + GRAVITY_M_S2)


class RigidBody:
    """Eq. 2 with the motor layer; ``step(cmd, h)`` advances one physics step."""

    def __init__(self, af: Airframe, state: RigidBodyState | None = None) -> None:
        self.af = af
        self.state = state or RigidBodyState()
        self.motors = MotorState()
        self.wind = Wind()
        self._h_cached = -1.0
        self._step_consts = (0.0,) * 5
        self._a_end_key: tuple | None = None
        self._a_end = (0.0, 0.0, 0.0)

    def step(self, cmd: tuple[float, float, float, float], h: float) -> None:
        af, s, mo = self.af, self.state, self.motors
        if h != self._h_cached:
            self._cache_step(h)
        decay, half, g1, q1, q_half = self._step_consts
        # Thrust and torques now and commanded (exact under the first-order lag).
        u0, tp0, tt0, tf0 = forces(af, mo.f1, mo.f2, mo.f3, mo.f4)
        uc, tpc, ttc, tfc = forces(af, *cmd)
        u_half = uc + (u0 - uc) * half
        u1 = uc + (u0 - uc) * decay
        # Angular subsystem, exact: η̈(t) = (τc + (τ0 − τc) e^{−t/τm}) / I, so
        # η(t) = η + η̇ t + (τc t²/2 + (τ0 − τc) q(t)) / I and η̇(t) = η̇ + (τc t + (τ0 − τc) g(t)) / I
        # with g(t) = τm (1 − e^{−t/τm}) and q(t) = τm (t − g(t)), precomputed per h.
        hh = 0.5 * h
        izz, iyy, ixx = af.izz_kg_m2, af.iyy_kg_m2, af.ixx_kg_m2
        dp, dt_, df = tp0 - tpc, tt0 - ttc, tf0 - tfc
        psi_h = s.psi + s.psi_dot * hh + (0.5 * tpc * hh * hh + dp * q_half) / izz
        th_h = s.theta + s.theta_dot * hh + (0.5 * ttc * hh * hh + dt_ * q_half) / iyy
        ph_h = s.phi + s.phi_dot * hh + (0.5 * tfc * hh * hh + df * q_half) / ixx
        psi1 = s.psi + s.psi_dot * h + (0.5 * tpc * h * h + dp * q1) / izz
        th1 = s.theta + s.theta_dot * h + (0.5 * ttc * h * h + dt_ * q1) / iyy
        ph1 = s.phi + s.phi_dot * h + (0.5 * tfc * h * h + df * q1) / ixx
        s.psi_dot += (tpc * h + dp * g1) / izz
        s.theta_dot += (ttc * h + dt_ * g1) / iyy
        s.phi_dot += (tfc * h + df * g1) / ixx

        key = (u0, s.psi, s.theta, s.phi)
        # The start of this step is the end of the last one unless something reset it.
        a0 = self._a_end if key == self._a_end_key else _thrust_accel(af, *key)
        ah = _thrust_accel(af, u_half, psi_h, th_h, ph_h)
        a1 = _thrust_accel(af, u1, psi1, th1, ph1)
        kd = af.drag_n_per_m_s / af.mass_kg
        w = self.wind.velocity
        pos = (s.n, s.e, s.d)
        vel = (s.vn, s.ve, s.vd)
        new_p, new_v, acc = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        for i in range(3):  # RK4 on p' = v, v' = a(t) − kd (v − w)
            v = vel[i]
            k1v = a0[i] - kd * (v - w[i])
            k2v = ah[i] - kd * (v + hh * k1v - w[i])
            k3v = ah[i] - kd * (v + hh * k2v - w[i])
            k4v = a1[i] - kd * (v + h * k3v - w[i])
            new_v[i] = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
            new_p[i] = pos[i] + h * (v + h / 6.0 * (k1v + k2v + k3v))
            acc[i] = a1[i] - kd * (new_v[i] - w[i])

        mo.f1 = cmd[0] + (mo.f1 - cmd[0]) * decay
        mo.f2 = cmd[1] + (mo.f2 - cmd[1]) * decay
        mo.f3 = cmd[2] + (mo.f3 - cmd[2]) * decay
        mo.f4 = cmd[3] + (mo.f4 - cmd[3]) * decay
        s.n, s.e, s.d = new_p
        s.vn, s.ve, s.vd = new_v
        s.an, s.ae, s.ad = acc
        s.psi, s.theta, s.phi = psi1, th1, ph1
        # Keyed on the integrated state: if ground contact changes it, the key misses.
        self._a_end_key = (u1, psi1, th1, ph1)
        self._a_end = a1
        self._ground_contact(u1)
    def _cache_step(self, h: float) -> None:
        """Per-step constants of the exact motor-lag / angular integration."""
        tau_m = self.af.motor_time_constant_s
        if tau_m > 0:
            decay, half = math.exp(-h / tau_m), math.exp(-0.5 * h / tau_m)
            g1, g_half = tau_m * (1.0 - decay), tau_m * (1.0 - half)
            q1, q_half = tau_m * (h - g1), tau_m * (0.5 * h - g_half)
        else:  # no lag: the commanded torque acts at once
            decay = half = g1 = g_half = q1 = q_half = 0.0
        self._step_consts = (decay, half, g1, q1, q_half)
        self._h_cached = h

    def _ground_contact(self, thrust: float) -> None:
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
            # Resting on the ground: held level, no sliding, no spinning.
            s.on_ground = True
            s.vn = s.ve = s.vd = 0.0
            s.an = s.ae = s.ad = 0.0
            s.theta = s.phi = 0.0
            s.theta_dot = s.phi_dot = s.psi_dot = 0.0
        else:
            s.on_ground = False

    def truth(self, t_s: float) -> KinematicTruth:
        """The kinematic truth the sensors see (``sim.truth``)."""
        s = self.state
        return KinematicTruth(
            t_s=t_s, pos_ned_m=(s.n, s.e, s.d), vel_ned_m_s=(s.vn, s.ve, s.vd),
            acc_ned_m_s2=(s.an, s.ae, s.ad),
            rotation=rotation_from_euler(s.psi, s.theta, s.phi),
            omega_body_rad_s=body_rates_from_euler_rates(s.theta, s.phi, s.psi_dot,
                                                         s.theta_dot, s.phi_dot))
