"""The paper's saturated autopilot (Section IV), in the heading frame.

Priority as in the paper: altitude through u, then yaw through τ_ψ, then the lateral
(roll) and forward (pitch) channels. With σ_M(s) = clip(s, −M, M) (Definition 1):

- Altitude, Eq. 27-28 (z up, h = −d):
  r̄ = −K_z1 (ḣ − ḣ_ref) − K_z2 (h − h_ref) + m (g + ḧ_ref),  u = r̄ / (cos θ cos φ).
- Yaw, Eq. 29: τ̃_ψ = −σ_ψ1(K_ψ1 (ψ̇ − ψ̇_ref)) − σ_ψ2(K_ψ2 (ψ − ψ_ref)).
- Roll / lateral, Eq. 31: τ̃_φ = −σ_φ1(K_φ1 (ẏ − ẏ_ref)) − σ_φ2(K_φ2 (y − y_ref))
  − σ_φ3(K_φ3 φ̇) − σ_φ4(K_φ4 (φ − φ_ref)).
- Pitch / forward, Eq. 32: τ̃_θ = σ_θ1(K_θ1 (ẋ − ẋ_ref)) + σ_θ2(K_θ2 (x − x_ref))
  − σ_θ3(K_θ3 θ̇) − σ_θ4(K_θ4 (θ − θ_ref)).

x and y here are the forward and right axes of the heading frame (NED errors rotated
by −ψ), so any heading works. τ̃ are the normalised torques of Eq. 2d-2f (rad/s²);
``torques`` multiplies by the inertia. φ_ref and θ_ref carry the acceleration
feed-forward through Eq. 30 (ÿ = g tan φ, ẍ = −g tan θ), which the paper sets to zero.

Gains come from pole placement on the linearised loops (``closed_loop_poles``): each
lateral channel is the chain y⁗ + K3 y‴ + K4 ÿ + g K1 ẏ + g K2 y = 0. The defaults
place the lateral poles at −3, −4, −9, −11 rad/s, altitude and yaw critically
damped at 2.5 and 4 rad/s: stable and without overshoot in the linear range. The
saturation bounds cap the tilt the position and velocity terms may ask for well below
what the angle and rate terms can oppose, so large errors cannot tip the vehicle over.

Drag and integrators. An autopilot that knows its airframe (``drag_ff`` = 1, the
default) adds the drag of the reference velocity, c/m·v_ref, to the acceleration
feed-forward. PX4's position controller does not (``drag_ff`` = 0): its loops build the
drag from their errors and from the velocity integrator, which ``k_i`` (horizontal) and
``k_zi`` (vertical) add, in NED, to the acceleration feed-forward:

  İ_h = −k_i (ė_v + (K_φ2/K_φ1) e_p),  İ_d = −k_zi (ė_vd + (K_z2/K_z1) e_pd),

e = estimate − reference, i.e. the integral of the velocity error a cascade of
proportional position and velocity loops would see (PX4's, with K2/K1 its position gain),
each axis held to ±``INTEGRAL_MAX_M_S2``. ``k_d`` takes k_d·v̇ off the horizontal
feed-forward, v̇ the estimated velocity's derivative low-passed at
``DERIVATIVE_CUTOFF_HZ`` (PX4's velocity-loop D term on the measured acceleration: it
damps the feed-forward too, to a/(1 + k_d) in steady acceleration). All three are 0 by
default; ``reset_integrators`` clears their states (the simulation does, on the ground).

Tunings (``tuning``): each named airframe flies with its own gains. ``iris``: the pole
placement above. ``px4_sih``: PX4's multicopter defaults mapped onto Eq. 31-32
(``cascade_gains``), no drag feed-forward, PX4's integrators and derivative term.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from planner.angles import wrap_pi
from sim.airframe import Airframe
from sim.records import record
from sim.setpoint import Setpoint
from sim.truth import GRAVITY_M_S2


def sat(value: float, bound: float) -> float:
    """σ of Definition 1: |σ| ≤ M."""
    return bound if value > bound else -bound if value < -bound else value


def _lateral_gains(poles: tuple[float, float, float, float]) -> tuple[float, ...]:
    """(K1, K2, K3, K4) so that s⁴ + K3 s³ + K4 s² + g K1 s + g K2 has these poles."""
    a, b, c, d = (-p for p in poles)
    e1 = a + b + c + d
    e2 = a * b + a * c + a * d + b * c + b * d + c * d
    e3 = a * b * c + a * b * d + a * c * d + b * c * d
    e4 = a * b * c * d
    return e3 / GRAVITY_M_S2, e4 / GRAVITY_M_S2, e1, e2


# The slow poles set what the structure without an integrator leaves behind: the drag
# (c per m/s) a lag of K4·c/(m·g·K2) × speed, and the jerk the tilt feed-forward cannot
# carry an error ∝ K3/(g·K2); at −3, −4 those are 14 ms × speed and 0.023 s².
_K1, _K2, _K3, _K4 = _lateral_gains((-3.0, -4.0, -9.0, -11.0))
# Saturation bounds, as the tilt (rad) each term alone may ask for (bound = K4 · tilt).
# A sum of saturations behaves only if each inner term dominates the ones outside it
# (Teel's nested-saturation condition): the position term may ask for 0.20 rad, the
# velocity term 0.30 rad (so it can always brake what the position term started), and
# the angle term can push back with up to 0.7 rad (40°), beyond what both together ask.
# A large position error is then flown at a bounded speed (σ_2 / K1 ≈ 0.53 m/s) instead
# of tipping the vehicle over.
_VEL_TILT_RAD = 0.30
_POS_TILT_RAD = 0.20
_ANGLE_BOUND_RAD = 0.7
_RATE_BOUND = 150.0
#: the most each integrator (``k_i``, ``k_zi``) carries per axis (m/s², 0.3 g): a steady
#: wind's or the drag's share, not a failure to hide
INTEGRAL_MAX_M_S2 = 3.0
#: the velocity derivative's low-pass cut-off (Hz) for ``k_d`` (PX4's MPC_VELD_LP)
DERIVATIVE_CUTOFF_HZ = 5.0


@dataclass(frozen=True)
class Param:
    """A tunable with its range, for the parameter protocol (name, default, min, max)."""

    default: float
    lo: float
    hi: float
    doc: str


@dataclass
class AutopilotGains:
    """Gains (K) and saturation bounds (M) of Eq. 27-32; units in each ``PARAMS`` doc.

    Altitude gains are per unit mass (multiplied by m): K_z1 in 1/s, K_z2 in 1/s².
    """

    k_z1: float = 5.0
    k_z2: float = 6.25
    k_psi1: float = 8.0
    k_psi2: float = 16.0
    m_psi1: float = 6.0
    m_psi2: float = 6.0
    k_phi1: float = _K1
    k_phi2: float = _K2
    k_phi3: float = _K3
    k_phi4: float = _K4
    m_phi1: float = _K4 * _VEL_TILT_RAD
    m_phi2: float = _K4 * _POS_TILT_RAD
    m_phi3: float = _RATE_BOUND
    m_phi4: float = _K4 * _ANGLE_BOUND_RAD
    k_theta1: float = _K1
    k_theta2: float = _K2
    k_theta3: float = _K3
    k_theta4: float = _K4
    m_theta1: float = _K4 * _VEL_TILT_RAD
    m_theta2: float = _K4 * _POS_TILT_RAD
    m_theta3: float = _RATE_BOUND
    m_theta4: float = _K4 * _ANGLE_BOUND_RAD
    tilt_max_rad: float = math.radians(35.0)
    #: share of the airframe's linear drag fed forward (1: all, knowing the airframe)
    drag_ff: float = 1.0
    #: velocity integrators, horizontal and vertical (1/s²: m/s² per second of 1 m/s error)
    k_i: float = 0.0
    k_zi: float = 0.0
    #: horizontal acceleration taken off per m/s² the vehicle is measured to accelerate
    #: (a derivative term on the velocity estimate, low-passed at ``DERIVATIVE_CUTOFF_HZ``)
    k_d: float = 0.0

    def set(self, name: str, value: float) -> None:
        """Set one gain by name, checking its range (ValueError otherwise)."""
        spec = PARAMS.get(name)
        if spec is None:
            raise ValueError(f"unknown autopilot parameter {name!r}")
        if not (isinstance(value, (int, float)) and math.isfinite(value)
                and spec.lo <= value <= spec.hi):
            raise ValueError(f"{name} must be in [{spec.lo}, {spec.hi}], got {value!r}")
        setattr(self, name, float(value))

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


PARAMS: dict[str, Param] = {}
for _f in fields(AutopilotGains):
    _default = _f.default
    if _f.name == "tilt_max_rad":
        PARAMS[_f.name] = Param(_default, math.radians(5), math.radians(60),
                                "largest tilt the attitude references may ask for (rad)")
    elif _f.name == "drag_ff":
        PARAMS[_f.name] = Param(_default, 0.0, 1.0, "share of the airframe's linear drag "
                                "the autopilot feeds forward (0: none, as PX4)")
    elif _f.name == "k_d":
        PARAMS[_f.name] = Param(_default, 0.0, 2.0, "velocity derivative gain, horizontal "
                                "(m/s² of setpoint per m/s² measured)")
    elif _f.name in ("k_i", "k_zi"):
        PARAMS[_f.name] = Param(_default, 0.0, 20.0, "velocity integrator gain, "
                                f"{'horizontal' if _f.name == 'k_i' else 'vertical'} (1/s²)")
    elif _f.name.startswith("m_"):
        PARAMS[_f.name] = Param(_default, 0.0, 500.0,
                                f"saturation bound of σ_{_f.name[2:]} (rad/s²)")
    else:
        PARAMS[_f.name] = Param(_default, 0.0, 1000.0, f"gain K_{_f.name[2:]}")


def cascade_gains(pos_p: float, vel_p: float, att_p: float, rate_tau_s: float,
                  pos_tilt_rad: float, vel_tilt_rad: float, angle_bound_rad: float,
                  **other: float) -> AutopilotGains:
    """Eq. 31-32 gains that fly as a cascade of proportional loops: position (``pos_p``,
    1/s) → velocity (``vel_p``, 1/s) → acceleration, as tilt → attitude (``att_p``,
    1/s) → a rate loop answering as a first-order lag (``rate_tau_s``).

    The rate loop gives φ̈ = (att_p (φ_ref' − φ) − φ̇) / τ, and the velocity loop asks
    for the tilt φ_ref' = φ_ref − vel_p (ė + pos_p e) / g, so (Eq. 31)
    K3 = 1/τ, K4 = att_p/τ, K1 = vel_p K4/g, K2 = vel_p pos_p K4/g: K2/K1 is the
    position gain, g K1/K4 the velocity gain. The bounds are the tilt (rad) each term
    alone may ask for, as the module's; ``other`` sets any other field.
    """
    k4 = att_p / rate_tau_s
    k1, k2, k3 = vel_p * k4 / GRAVITY_M_S2, vel_p * pos_p * k4 / GRAVITY_M_S2, 1.0 / rate_tau_s
    lateral = {"1": k1, "2": k2, "3": k3, "4": k4}
    bounds = {"1": k4 * vel_tilt_rad, "2": k4 * pos_tilt_rad, "3": _RATE_BOUND,
              "4": k4 * angle_bound_rad}
    return AutopilotGains(**{f"k_{axis}{n}": v for axis in ("phi", "theta")
                             for n, v in lateral.items()},
                          **{f"m_{axis}{n}": v for axis in ("phi", "theta")
                             for n, v in bounds.items()}, **other)


#: PX4's multicopter position and attitude controllers at their defaults on SIH (as PX4
#: SITL reports them): MPC_XY_P 0.95, MPC_XY_VEL_P_ACC 1.8, MPC_XY_VEL_I_ACC 0.4,
#: MPC_XY_VEL_D_ACC 0.2 (PX4 low-passes the velocity's derivative at MPC_VELD_LP, 5 Hz),
#: MC_ROLL_P = MC_PITCH_P 4, MPC_Z_P 1, MPC_Z_VEL_P_ACC 4, MPC_Z_VEL_I_ACC 2,
#: MPC_TILTMAX_AIR 45°. Its rate loop is taken as a 50 ms lag (SIH's thrust lag,
#: SIH_T_TAU, is the airframe's). Not modelled: PX4's hover-thrust estimate (our
#: autopilot knows its mass), its yaw weighting, its estimator.
#: Checked against fast_2d flown on PX4 SITL at real time (no replanning; 4 and 5 runs):
#: PX4's estimate flew 1.12-1.26 m RMS off the plan without the drag feed-forward and
#: 0.39-0.55 m with it (``--drag-ff auto``); run to run it varies by 0.35-0.41 m RMS
#: (its estimator), and the part that repeats is 1.13 and 0.22 m RMS. On this tuning
#: and airframe in lockstep: 1.10 and 0.25 m, its error within 0.25 and 0.19 m RMS of
#: the mean of PX4's runs, about what that mean still holds of PX4's own scatter.
PX4_SIH_GAINS = cascade_gains(
    pos_p=0.95, vel_p=1.8, att_p=4.0, rate_tau_s=0.05,
    # PX4 bounds neither term below its 45° (the position loop asks for up to
    # MPC_XY_VEL_MAX, 12 m/s): wider bounds than iris's, still nested (0.3 + 0.45 < 0.785)
    pos_tilt_rad=0.30, vel_tilt_rad=0.45, angle_bound_rad=math.radians(45.0),
    k_z1=4.0, k_z2=4.0, tilt_max_rad=math.radians(45.0), drag_ff=0.0, k_i=0.4, k_zi=2.0,
    k_d=0.2)

#: each named airframe's tuning (``sim.airframe.AIRFRAMES``)
TUNINGS: dict[str, AutopilotGains] = {"iris": AutopilotGains(), "px4_sih": PX4_SIH_GAINS}


def tuning(airframe_name: str) -> AutopilotGains:
    """A fresh copy of the gains ``airframe_name`` flies with (iris's for an airframe
    without a tuning of its own)."""
    return replace(TUNINGS.get(airframe_name, TUNINGS["iris"]))


@dataclass(frozen=True)
class AutopilotInput:
    """What the autopilot sees of the vehicle: the EKF's estimate, never the truth.

    NED position (m) and velocity (m/s); paper Euler angles ψ, θ, φ (rad) and their
    rates (rad/s).
    """

    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    psi: float
    theta: float
    phi: float
    psi_dot: float
    theta_dot: float
    phi_dot: float


@record
class AutopilotOutput:
    """Thrust u (N) and body torques (N·m), plus the references used (for logging)."""

    thrust_n: float
    tau_psi_nm: float
    tau_theta_nm: float
    tau_phi_nm: float
    theta_ref: float
    phi_ref: float


class Autopilot:
    """Eq. 27-32 on an airframe; ``update(setpoint, estimate)`` → thrust and torques.

    ``gains`` default to the airframe's tuning; ``dt_s`` is the time between two
    updates (the control period), over which the integrators integrate.
    """

    def __init__(self, af: Airframe, gains: AutopilotGains | None = None,
                 dt_s: float = 1.0 / 250.0) -> None:
        self.af = af
        self.gains = gains or tuning(af.name)
        self.dt_s = dt_s
        self._drag_per_kg = af.drag_n_per_m_s / af.mass_kg
        #: the integrators' accelerations, NED (m/s²)
        self.integral_ned_m_s2 = (0.0, 0.0, 0.0)
        #: the horizontal velocity last seen and its low-passed derivative (``k_d``)
        self._vel_prev: tuple[float, float] | None = None
        self._vel_dot = (0.0, 0.0)
        self._lowpass = dt_s / (dt_s + 1.0 / (2.0 * math.pi * DERIVATIVE_CUTOFF_HZ))

    def reset_integrators(self) -> None:
        """Clear the integrators and the velocity derivative."""
        self.integral_ned_m_s2 = (0.0, 0.0, 0.0)
        self._vel_prev, self._vel_dot = None, (0.0, 0.0)

    def update(self, sp: Setpoint, est: AutopilotInput) -> AutopilotOutput:
        """Thrust and torques for the setpoint ``sp`` from the estimate ``est``."""
        return self.update_values(sp, est.pos_ned_m, est.vel_ned_m_s, est.psi, est.theta,
                                  est.phi, est.psi_dot, est.theta_dot, est.phi_dot)

    def update_values(self, sp: Setpoint, pos_ned_m: tuple[float, float, float],
                      vel_ned_m_s: tuple[float, float, float], psi: float, theta: float,
                      phi: float, psi_dot: float, theta_dot: float,
                      phi_dot: float) -> AutopilotOutput:
        """:meth:`update` with the :class:`AutopilotInput` fields passed one by one.

        The simulation loop calls this with the estimate's values at every control tick,
        which spares it building an ``AutopilotInput`` each time.
        """
        # Each input and gain is read once (this runs at every control tick).
        g, af = self.gains, self.af
        m = af.mass_kg
        cps, sps = math.cos(psi), math.sin(psi)
        # Errors in NED for the axes the setpoint uses (an unused field contributes 0).
        pn, pe, pd = pos_ned_m
        sp_pos, vref, aref = sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2
        if sp_pos is None:
            epn = epe = epd = 0.0
        else:
            epn, epe, epd = pn - sp_pos[0], pe - sp_pos[1], pd - sp_pos[2]
        vn, ve, vd = vel_ned_m_s
        kdv = g.k_d
        if kdv:   # the measured acceleration, before vn, ve become errors
            prev, lp = self._vel_prev, self._lowpass
            dn, de = self._vel_dot
            if prev is not None:
                dn += lp * ((vn - prev[0]) / self.dt_s - dn)
                de += lp * ((ve - prev[1]) / self.dt_s - de)
            self._vel_prev, self._vel_dot = (vn, ve), (dn, de)
        if vref:
            vn, ve, vd = vn - vref[0], ve - vref[1], vd - vref[2]
        an, ae, ad = aref or (0.0, 0.0, 0.0)
        if aref and vref:
            # Drag feed-forward: holding the reference velocity against the airframe's
            # linear drag (F = −c v, still air) takes c/m · v_ref more acceleration;
            # without it (nor an integrator) the loops lag by K4·c/(m·g·K2) × speed.
            kd = self._drag_per_kg * g.drag_ff
            an, ae, ad = an + kd * vref[0], ae + kd * vref[1], ad + kd * vref[2]
        ki, kzi = g.k_i, g.k_zi
        integrating = ki or kzi or kdv
        if ki or kzi:
            # The velocity integrators (module docstring), into the feed-forward.
            dt, lim = self.dt_s, INTEGRAL_MAX_M_S2
            i_n, i_e, i_d = self.integral_ned_m_s2
            if ki:
                r = g.k_phi2 / g.k_phi1 if g.k_phi1 else 0.0
                i_n -= ki * dt * (vn + r * epn)
                i_e -= ki * dt * (ve + r * epe)
                i_n = lim if i_n > lim else -lim if i_n < -lim else i_n
                i_e = lim if i_e > lim else -lim if i_e < -lim else i_e
            if kzi:
                i_d -= kzi * dt * (vd + (g.k_z2 / g.k_z1 if g.k_z1 else 0.0) * epd)
                i_d = lim if i_d > lim else -lim if i_d < -lim else i_d
            self.integral_ned_m_s2 = (i_n, i_e, i_d)
            an, ae, ad = an + i_n, ae + i_e, ad + i_d
        if kdv:
            an, ae = an - kdv * dn, ae - kdv * de

        # Altitude, Eq. 27-28 (h = −d, so the signs of the down errors flip).
        r_bar = (-g.k_z1 * (-vd) - g.k_z2 * (-epd)) * m + m * (GRAVITY_M_S2 - ad)
        # max(0.2, ·) and the clip to [0, u_max], as comparisons (min/max calls cost several
        # times as much: ``benchmarks/bench_sim.py --micro``).
        tilt = math.cos(theta) * math.cos(phi)
        tilt = tilt if tilt > 0.2 else 0.2
        thrust = r_bar / tilt
        thrust = thrust if thrust > 0.0 else 0.0
        u_max = af.thrust_max_n
        thrust = thrust if thrust < u_max else u_max

        # Yaw, Eq. 29 (the error is wrapped: headings are not).
        yaw_rate_ref = sp.yaw_rate_rad_s
        tau_psi = -sat(g.k_psi1 * (psi_dot - (yaw_rate_ref or 0.0)), g.m_psi1)
        if sp.yaw_rad is not None:
            tau_psi -= sat(g.k_psi2 * wrap_pi(psi - sp.yaw_rad), g.m_psi2)

        # Heading frame: forward x along ψ, lateral y to the right.
        ex, ey = cps * epn + sps * epe, -sps * epn + cps * epe
        evx, evy = cps * vn + sps * ve, -sps * vn + cps * ve
        if aref or integrating:  # acceleration feed-forward, Eq. 30: tilted references
            ax, ay = cps * an + sps * ae, -sps * an + cps * ae
            tilt_max = g.tilt_max_rad
            phi_ref = sat(math.atan2(ay, GRAVITY_M_S2), tilt_max)
            theta_ref = sat(math.atan2(-ax, GRAVITY_M_S2), tilt_max)
        else:  # none (hold, take-off, land): level, as atan2(0, g) is
            phi_ref = theta_ref = 0.0

        # Roll / lateral, Eq. 31; pitch / forward, Eq. 32.
        tau_phi = (-sat(g.k_phi1 * evy, g.m_phi1) - sat(g.k_phi2 * ey, g.m_phi2)
                   - sat(g.k_phi3 * phi_dot, g.m_phi3)
                   - sat(g.k_phi4 * (phi - phi_ref), g.m_phi4))
        tau_theta = (sat(g.k_theta1 * evx, g.m_theta1) + sat(g.k_theta2 * ex, g.m_theta2)
                     - sat(g.k_theta3 * theta_dot, g.m_theta3)
                     - sat(g.k_theta4 * (theta - theta_ref), g.m_theta4))
        return AutopilotOutput(thrust, tau_psi * af.izz_kg_m2, tau_theta * af.iyy_kg_m2,
                               tau_phi * af.ixx_kg_m2, theta_ref, phi_ref)


def closed_loop_poles(gains: AutopilotGains, mass_kg: float = 1.0) -> dict[str, list[complex]]:
    """Poles of the linearised (unsaturated, hover) loops, per channel (rad/s)."""
    import numpy as np

    del mass_kg  # altitude gains are per unit mass
    g = GRAVITY_M_S2
    return {
        "altitude": list(np.roots([1.0, gains.k_z1, gains.k_z2])),
        "yaw": list(np.roots([1.0, gains.k_psi1, gains.k_psi2])),
        "lateral": list(np.roots([1.0, gains.k_phi3, gains.k_phi4, g * gains.k_phi1,
                                  g * gains.k_phi2])),
        "forward": list(np.roots([1.0, gains.k_theta3, gains.k_theta4, g * gains.k_theta1,
                                  g * gains.k_theta2])),
    }
