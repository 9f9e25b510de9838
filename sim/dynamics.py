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

    def step(self, cmd: tuple[float, float, float, float], h: float) -> None:
        af, s, m = self.af, self.state, self.motors
        tau_m = af.motor_time_constant_s
        decay = math.exp(-h / tau_m) if tau_m > 0 else 0.0
        half = math.exp(-0.5 * h / tau_m) if tau_m > 0 else 0.0
        # Thrust and torques now, at h/2 and at h (exact under the first-order lag).
        u0, tp0, tt0, tf0 = forces(af, m.f1, m.f2, m.f3, m.f4)
        uc, tpc, ttc, tfc = forces(af, *cmd)
        u_half = uc + (u0 - uc) * half
        u1 = uc + (u0 - uc) * decay

        # Angular subsystem, exact: η̈(t) = (τc + (τ0 − τc) e^{−t/τm}) / I.
        def angle(eta: float, rate: float, t0: float, tc: float, inertia: float,
                  t: float, k: float) -> tuple[float, float]:
            lag = (t0 - tc) * tau_m
            return (eta + rate * t + (0.5 * tc * t * t + lag * (t - tau_m * (1.0 - k))) / inertia,
                    rate + (tc * t + lag * (1.0 - k)) / inertia)

        psi_h, _ = angle(s.psi, s.psi_dot, tp0, tpc, af.izz_kg_m2, 0.5 * h, half)
        th_h, _ = angle(s.theta, s.theta_dot, tt0, ttc, af.iyy_kg_m2, 0.5 * h, half)
        ph_h, _ = angle(s.phi, s.phi_dot, tf0, tfc, af.ixx_kg_m2, 0.5 * h, half)
        psi1, psi_dot1 = angle(s.psi, s.psi_dot, tp0, tpc, af.izz_kg_m2, h, decay)
        th1, th_dot1 = angle(s.theta, s.theta_dot, tt0, ttc, af.iyy_kg_m2, h, decay)
        ph1, ph_dot1 = angle(s.phi, s.phi_dot, tf0, tfc, af.ixx_kg_m2, h, decay)

        a0 = _thrust_accel(af, u0, s.psi, s.theta, s.phi)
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
            k2v = ah[i] - kd * (v + 0.5 * h * k1v - w[i])
            k3v = ah[i] - kd * (v + 0.5 * h * k2v - w[i])
            k4v = a1[i] - kd * (v + h * k3v - w[i])
            new_v[i] = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
            new_p[i] = pos[i] + h / 6.0 * (v + 2.0 * (v + 0.5 * h * k1v)
                                           + 2.0 * (v + 0.5 * h * k2v) + (v + h * k3v))
            acc[i] = a1[i] - kd * (new_v[i] - w[i])

        m.step(af, cmd, h)
        s.n, s.e, s.d = new_p
        s.vn, s.ve, s.vd = new_v
        s.an, s.ae, s.ad = acc
        s.psi, s.psi_dot = psi1, psi_dot1
        s.theta, s.theta_dot = th1, th_dot1
        s.phi, s.phi_dot = ph1, ph_dot1
        self._ground_contact(u1)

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
