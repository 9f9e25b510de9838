"""What the vehicle knows of itself at a control tick: its estimate, as its modes read it.

The simulation loop builds one :class:`NavState` per control tick from the EKF (never
the truth) and hands it to ``Vehicle.update``; the vehicle passes it on to the parts
that decide its setpoint (``sim.navigator``, ``sim.mode_setpoints``) and to its land
detector (``sim.land_detector``). A leaf module, so that all of them can name it.
"""

from __future__ import annotations

from sim.records import record


@record
class NavState:
    """The estimate at a control tick (NED, SI units, rad).

    Attributes:
        t_s: simulation time (s).
        pos_ned_m, vel_ned_m_s: estimated position (m) and velocity (m/s).
        yaw_rad: estimated heading.
        estimator_healthy: the estimate can be flown on (position and attitude aligned).
        thrust_fraction: the last commanded thrust over the hover thrust (1 = hover).
    """

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    yaw_rad: float
    estimator_healthy: bool
    thrust_fraction: float
