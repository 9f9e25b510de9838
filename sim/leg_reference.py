"""The auto modes' straight-leg reference: the point the autopilot tracks along a leg.

PX4's position controller flies Mission and RTL through a trajectory generator
(``FlightTaskAuto``) that moves a reference along the straight leg between two points at
``MPC_XY_CRUISE``, accelerating and braking with ``MPC_ACC_HOR``, so that it arrives at
the leg's end at the speed the next turn allows. :class:`LegReference` is that
generator, simpler and cheaper (plain float arithmetic at the control rate); the
navigator (``sim.navigator``) decides the legs, this module flies them.

- **Leg.** From ``start_ned_m`` to ``end_ned_m`` (NED, m): unit direction ``direction``,
  length ``length_m``, to be reached at ``end_speed_m_s``. The speed along it is capped
  at ``path_speed_m_s``: the largest at which the horizontal part stays within the
  cruise speed ``cruise_m_s`` and the vertical part within ``climb_m_s`` /
  ``descent_m_s``.
- **Reference.** A point (``pos_ned_m``, ``vel_ned_m_s``) integrated at every control
  tick (``advance``, explicit Euler over dt ≤ ``MAX_DT_S``): its velocity is steered
  toward a *desired* velocity w = v_al·u − k·x, the speed profile below along the leg's
  direction u plus a pull back onto the leg's line (x the offset from it, k =
  ``CROSS_TRACK_GAIN``), with |w_h| ≤ ``cruise_m_s`` and −``climb_m_s`` ≤ w_d ≤
  ``descent_m_s``; the change is limited to ``MPC_ACC_HOR`` (m/s², horizontal norm) and
  ``MPC_ACC_UP_MAX`` / ``MPC_ACC_DOWN_MAX`` vertically. PX4's generator is also
  jerk-limited (``MPC_JERK_AUTO``); this one is not.
- **Speed profile.** v_al = min(path speed, √(v_end² + 2·a·d), v_end + ``STOP_GAIN``·s_left)
  with s_left the distance left along the leg and d = s_left minus ``brake_offset_m``
  (0 when v_end = 0, else the acceptance radius, so that the turn speed is reached
  where the vehicle starts to turn); past the end, v_al = ``STOP_GAIN``·s_left < 0 (back
  to it). If the vehicle falls behind the reference by more than ``ERR_MAX_M`` / 2 the
  reference slows down, and waits at ``ERR_MAX_M`` (PX4's time stretch,
  ``MPC_XY_ERR_MAX``).
- **Yaw.** Turned toward ``yaw_target_rad`` at ``MPC_YAWRAUTO_MAX`` (deg/s); the target is
  the leg's bearing (``MPC_YAW_MODE`` 0) unless the leg is given one.
- **Setpoint.** Position, velocity and acceleration feed-forward, yaw and yaw rate
  (``sim.setpoint.Setpoint``, NED, SI units, rad).

:func:`corner_speed` is the speed at which a leg ends when the vehicle turns there
(PX4's ``computeMaxSpeedInWaypoint``).
"""

from __future__ import annotations

import math

from planner.angles import wrap_pi
from sim.nav_state import NavState
from sim.setpoint import Setpoint
from sim.vehicle_params import VehicleParams

Vec3 = tuple[float, float, float]

CROSS_TRACK_GAIN = 1.0    # 1/s: desired velocity back onto the leg per metre off it
STOP_GAIN = 2.0           # 1/s: along-track speed per metre in the last metres to a stop
ERR_MAX_M = 2.0           # PX4 MPC_XY_ERR_MAX: the reference waits for the vehicle beyond this
MAX_DT_S = 0.1            # a longer gap between ticks is integrated as this much


def corner_speed(prev_ne: tuple[float, float], wp_ne: tuple[float, float],
                 next_ne: tuple[float, float], accept_radius_m: float, acc_m_s2: float,
                 traj_p: float, cruise_m_s: float) -> float:
    """The horizontal speed (m/s) at waypoint ``wp`` between the legs prev→wp→next.

    PX4's ``computeMaxSpeedInWaypoint``: a circle tangent to both legs at the acceptance
    radius R, flown with the lateral acceleration ``traj_p · acc_m_s2``, gives
    v = √(traj_p · a · R · tan(α/2)), α the angle at ``wp`` between the two legs (π when
    straight on, 0 when turning back). Capped at the cruise speed and at the speed from
    which the vehicle can still stop at ``next`` (√(2 a |wp→next|)).
    """
    n1, e1 = prev_ne[0] - wp_ne[0], prev_ne[1] - wp_ne[1]
    n2, e2 = next_ne[0] - wp_ne[0], next_ne[1] - wp_ne[1]
    l1, l2 = math.hypot(n1, e1), math.hypot(n2, e2)
    if l1 < 1e-3 or l2 < 1e-3:
        return 0.0
    cos_alpha = (n1 * n2 + e1 * e2) / (l1 * l2)
    alpha = math.acos(max(-1.0, min(1.0, cos_alpha)))
    speed = cruise_m_s if alpha > math.pi - 1e-3 else \
        math.sqrt(traj_p * acc_m_s2 * accept_radius_m * math.tan(alpha / 2.0))
    return min(speed, cruise_m_s, math.sqrt(2.0 * acc_m_s2 * l2))


class LegReference:
    """The reference along one straight leg at a time (module docstring).

    Contract: :meth:`reset` starts it where the vehicle is; :meth:`set_leg` gives it a
    leg (it keeps its position and velocity: a new leg is flown from wherever the
    reference is); at every control tick :meth:`tick_dt` gives the time step and
    :meth:`advance` the setpoint; :meth:`arrived` says whether the vehicle is within
    acceptance of the leg's end. All fields are public and read-only to others.
    """

    def __init__(self) -> None:
        # The reference: position (m), velocity (m/s), heading and its target (rad), and
        # the time of the last tick (s; None before the first).
        self.pos_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
        self.yaw_rad = 0.0
        self.yaw_target_rad = 0.0
        self.t_s: float | None = None
        # The leg: its ends (m), unit direction, length (m), the speed at its end and the
        # distance before the end at which that speed is due (m), the speed caps (m/s),
        # and the horizontal acceptance radius (m).
        self.start_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.end_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.direction: Vec3 = (0.0, 0.0, 0.0)
        self.length_m = 0.0
        self.end_speed_m_s = 0.0
        self.brake_offset_m = 0.0
        self.path_speed_m_s = 0.0
        self.cruise_m_s = 0.0
        self.climb_m_s = 0.0
        self.descent_m_s = 0.0
        self.accept_m = 0.0

    def reset(self, nav: NavState) -> None:
        """Start from the vehicle's estimate: position, velocity, heading, time; the
        leg's end is where the vehicle is (nothing to fly until :meth:`set_leg`)."""
        self.pos_ned_m = nav.pos_ned_m
        self.vel_ned_m_s = nav.vel_ned_m_s
        self.yaw_rad = nav.yaw_rad
        self.yaw_target_rad = nav.yaw_rad
        self.end_ned_m = nav.pos_ned_m
        self.t_s = nav.t_s

    def tick_dt(self, t_s: float) -> float:
        """The time step (s) since the last tick, at most ``MAX_DT_S``; ``t_s`` is now
        the last tick."""
        t0, self.t_s = self.t_s, t_s
        dt = t_s - t0 if t0 is not None else 0.0
        return dt if dt < MAX_DT_S else MAX_DT_S

    def set_leg(self, a: Vec3, b: Vec3, v_end: float, accept_m: float, cruise_m_s: float,
                climb_m_s: float, descent_m_s: float, yaw: float | None = None) -> None:
        """Fly from ``a`` to ``b`` (NED, m), arriving at ``v_end`` (m/s) within
        ``accept_m`` (m) horizontally; horizontal speed ≤ ``cruise_m_s``, climb ≤
        ``climb_m_s``, descent ≤ ``descent_m_s`` (m/s). ``yaw`` (rad): the heading to
        turn to; None: the leg's bearing if it is longer than 0.5 m horizontally, else
        the heading target stays."""
        self.start_ned_m, self.end_ned_m = a, b
        dn, de, dd = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        length = math.sqrt(dn * dn + de * de + dd * dd)
        self.length_m = length
        self.cruise_m_s = cruise_m_s
        self.climb_m_s = climb_m_s
        self.descent_m_s = descent_m_s
        if length < 1e-6:
            self.direction = (0.0, 0.0, 0.0)
            self.path_speed_m_s = 0.0
        else:
            un, ue, ud = dn / length, de / length, dd / length
            self.direction = (un, ue, ud)
            uh = math.hypot(un, ue)
            v_path = cruise_m_s / uh if uh > 1e-6 else math.inf
            if ud < -1e-6:
                v_path = min(v_path, climb_m_s / -ud)
            elif ud > 1e-6:
                v_path = min(v_path, descent_m_s / ud)
            self.path_speed_m_s = v_path
        self.end_speed_m_s = min(v_end, self.path_speed_m_s)
        # Turning: be at the corner speed when the acceptance circle is reached.
        self.brake_offset_m = min(accept_m, length) if v_end > 0.0 else 0.0
        self.accept_m = accept_m
        if yaw is not None:
            self.yaw_target_rad = yaw
        elif math.hypot(dn, de) > 0.5:
            self.yaw_target_rad = math.atan2(de, dn)

    def arrived(self, pos_ned_m: Vec3, alt_accept_m: float) -> bool:
        """``pos_ned_m`` within the acceptance radius of the leg's end horizontally and
        within ``alt_accept_m`` (m) of its altitude."""
        b, pos = self.end_ned_m, pos_ned_m
        return (math.hypot(pos[0] - b[0], pos[1] - b[1]) < self.accept_m
                and abs(pos[2] - b[2]) < alt_accept_m)

    def advance(self, pos_ned_m: Vec3, dt: float, params: VehicleParams) -> Setpoint:
        """Advance the reference by ``dt`` (s) along the leg, the vehicle at
        ``pos_ned_m`` (its estimate); the setpoint it makes. ``params``: the
        accelerations (``MPC_ACC_HOR``, ``MPC_ACC_UP_MAX``, ``MPC_ACC_DOWN_MAX``) and the
        heading rate (``MPC_YAWRAUTO_MAX``)."""
        p = params
        rn, re, rd = self.pos_ned_m
        vn, ve, vd = self.vel_ned_m_s
        an, ae, ad = self.start_ned_m
        un, ue, ud = self.direction
        # Along-track distance left and the offset from the leg's line.
        s = (rn - an) * un + (re - ae) * ue + (rd - ad) * ud
        left = self.length_m - s
        xn, xe, xd = rn - an - s * un, re - ae - s * ue, rd - ad - s * ud
        v_end = self.end_speed_m_s
        if left > 0.0:
            brake = left - self.brake_offset_m
            v_al = math.sqrt(v_end * v_end + 2.0 * p.MPC_ACC_HOR * (brake if brake > 0.0
                                                                     else 0.0))
            v_al = min(v_al, self.path_speed_m_s, v_end + STOP_GAIN * left)
        else:   # past the end (the vehicle lagging at a corner): come back to it
            v_al = STOP_GAIN * left
        # Time stretch: wait for a vehicle that has fallen behind the reference.
        pos = pos_ned_m
        err = math.sqrt((pos[0] - rn) ** 2 + (pos[1] - re) ** 2 + (pos[2] - rd) ** 2)
        if err > 0.5 * ERR_MAX_M and v_al > 0.0:
            stretch = 2.0 - 2.0 * err / ERR_MAX_M
            v_al *= stretch if stretch > 0.0 else 0.0
        k = CROSS_TRACK_GAIN
        wn, we, wd = v_al * un - k * xn, v_al * ue - k * xe, v_al * ud - k * xd
        wh = math.hypot(wn, we)
        v_h = self.cruise_m_s
        if wh > v_h:
            wn, we = wn * v_h / wh, we * v_h / wh
        vz_up, vz_dn = self.climb_m_s, self.descent_m_s
        wd = -vz_up if wd < -vz_up else vz_dn if wd > vz_dn else wd
        # Acceleration toward the desired velocity: horizontal limited in norm to
        # MPC_ACC_HOR, vertical to MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX.
        if dt > 0.0:
            acc_n, acc_e, acc_d = (wn - vn) / dt, (we - ve) / dt, (wd - vd) / dt
            acc = math.hypot(acc_n, acc_e)
            a_max = p.MPC_ACC_HOR
            if acc > a_max:
                scale = a_max / acc
                acc_n, acc_e = acc_n * scale, acc_e * scale
            if acc_d < -p.MPC_ACC_UP_MAX:
                acc_d = -p.MPC_ACC_UP_MAX
            elif acc_d > p.MPC_ACC_DOWN_MAX:
                acc_d = p.MPC_ACC_DOWN_MAX
            vn, ve, vd = vn + acc_n * dt, ve + acc_e * dt, vd + acc_d * dt
            self.vel_ned_m_s = (vn, ve, vd)
            self.pos_ned_m = (rn + vn * dt, re + ve * dt, rd + vd * dt)
            # Yaw toward the target at MPC_YAWRAUTO_MAX.
            step_max = math.radians(p.MPC_YAWRAUTO_MAX) * dt
            dy = wrap_pi(self.yaw_target_rad - self.yaw_rad)
            dy = step_max if dy > step_max else -step_max if dy < -step_max else dy
            self.yaw_rad += dy
            yaw_rate = dy / dt
        else:
            acc_n = acc_e = acc_d = 0.0
            yaw_rate = 0.0
        return Setpoint(pos_ned_m=self.pos_ned_m, vel_ned_m_s=self.vel_ned_m_s,
                        acc_ned_m_s2=(acc_n, acc_e, acc_d), yaw_rad=self.yaw_rad,
                        yaw_rate_rad_s=yaw_rate)
