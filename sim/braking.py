"""Braking to a stop when HOLD begins at speed, as PX4's auto modes do.

PX4 entering Hold (AUTO.LOITER) in flight does not hold the point where the switch
happened: it brakes along its path and holds where it stops. Holding the switch point
instead makes the vehicle overshoot it and fly back (at the autopilot's saturated
approach speed, about 0.5 m/s). :class:`Brake` is the reference of that stop: from
position p0 at horizontal velocity v0 (speed s, direction u), a constant deceleration
``a`` (``MPC_ACC_HOR``) for t_stop = s / a,

    p(t) = p0 + u (s t − a t² / 2),   v(t) = u (s − a t),   acc(t) = −a u,

ending at the stopping point p0 + u s² / (2 a), which HOLD then keeps. The altitude
and heading are those HOLD began with.
"""

from __future__ import annotations

import math

from sim.setpoint import Setpoint

#: below this horizontal speed (m/s) HOLD holds where it is, without a braking leg
BRAKE_FROM_M_S = 0.3


class Brake:
    """The braking reference from a HOLD's start; ``stop`` is the pose held after it."""

    __slots__ = ("_t0", "_p0", "_u", "_s", "_a", "t_stop_s", "stop")

    def __init__(self, t0_s: float, pos_ned_m, vel_ned_m_s, yaw_rad: float,
                 decel_m_s2: float) -> None:
        n, e, d = pos_ned_m
        s = math.hypot(vel_ned_m_s[0], vel_ned_m_s[1])
        self._t0, self._p0, self._s, self._a = t0_s, (n, e, d), s, decel_m_s2
        self._u = (vel_ned_m_s[0] / s, vel_ned_m_s[1] / s) if s > 0.0 else (0.0, 0.0)
        self.t_stop_s = s / decel_m_s2
        reach = s * s / (2.0 * decel_m_s2)
        self.stop = Setpoint(pos_ned_m=(n + self._u[0] * reach, e + self._u[1] * reach, d),
                             vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rad=yaw_rad)

    @staticmethod
    def needed(vel_ned_m_s) -> bool:
        return math.hypot(vel_ned_m_s[0], vel_ned_m_s[1]) >= BRAKE_FROM_M_S

    def setpoint(self, t_s: float) -> Setpoint | None:
        """The braking reference at ``t_s``; None once stopped (hold ``stop``)."""
        tau = t_s - self._t0
        if tau >= self.t_stop_s:
            return None
        s, a, (un, ue), (n, e, d) = self._s, self._a, self._u, self._p0
        dist, v = s * tau - 0.5 * a * tau * tau, s - a * tau
        return Setpoint(pos_ned_m=(n + un * dist, e + ue * dist, d),
                        vel_ned_m_s=(un * v, ue * v, 0.0), acc_ned_m_s2=(-un * a, -ue * a, 0.0),
                        yaw_rad=self.stop.yaw_rad)
