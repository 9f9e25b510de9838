"""The land detector: is the vehicle on the ground, about to be, or flying?

PX4 runs it as its own module (``src/modules/land_detector``): it watches the estimate
and the thrust asked and publishes ``vehicle_land_detected``, which the commander (the
auto-disarm, the arming checks) and the navigator read. :class:`LandDetector` is that
module for this vehicle, fed the :class:`~sim.nav_state.NavState` at every control tick:

- **maybe landed**: near the ground (less than ``NEAR_GROUND_M`` above the ground's
  altitude, the arming point's), slow (|v_d| < ``LNDMC_Z_VEL_MAX`` and |v_h| <
  ``LNDMC_XY_VEL_MAX``, m/s) and little thrust asked (the thrust fraction below
  ``LOW_THRUST_FRACTION`` of hover, or disarmed);
- **landed**: maybe landed for ``TRIGGER_S`` without a break; it stays landed until the
  vehicle, armed, leaves the ground (rises above ``NEAR_GROUND_M``);
- **in air**: otherwise.

The vehicle starts landed.
"""

from __future__ import annotations

import math
from enum import Enum

from sim.nav_state import NavState
from sim.vehicle_params import VehicleParams

NEAR_GROUND_M = 0.15         # m above the ground's altitude that still counts as on it
LOW_THRUST_FRACTION = 0.9    # of the hover thrust: below it, the vehicle is not holding itself up
TRIGGER_S = 0.5              # s maybe landed before landed


class LandState(Enum):
    """The detector's verdict, as PX4's ``vehicle_land_detected`` (landed, maybe_landed)."""

    IN_AIR = "in_air"
    MAYBE_LANDED = "maybe_landed"
    LANDED = "landed"


class LandDetector:
    """Landed / maybe landed / in air from the estimate (module docstring).

    :meth:`update` at every control tick returns the state; ``landed`` is the last
    verdict (True before the first tick).
    """

    def __init__(self) -> None:
        self.landed = True
        self._low_motion_since: float | None = None   # when "maybe landed" began (s)

    def update(self, nav: NavState, ground_d_m: float, armed: bool,
               params: VehicleParams) -> LandState:
        """This tick's state, from ``nav``, the ground's altitude (NED down, m), whether
        the vehicle is armed, and ``LNDMC_Z_VEL_MAX`` / ``LNDMC_XY_VEL_MAX``."""
        near_ground = nav.pos_ned_m[2] > ground_d_m - NEAR_GROUND_M
        slow = abs(nav.vel_ned_m_s[2]) < params.LNDMC_Z_VEL_MAX and \
            math.hypot(nav.vel_ned_m_s[0], nav.vel_ned_m_s[1]) < params.LNDMC_XY_VEL_MAX
        low_thrust = nav.thrust_fraction < LOW_THRUST_FRACTION or not armed
        if near_ground and slow and low_thrust:
            if self._low_motion_since is None:
                self._low_motion_since = nav.t_s
            if not self.landed and nav.t_s - self._low_motion_since >= TRIGGER_S:
                self.landed = True
        else:
            self._low_motion_since = None
            if self.landed and armed and not near_ground:
                self.landed = False
        if self.landed:
            return LandState.LANDED
        return LandState.IN_AIR if self._low_motion_since is None else LandState.MAYBE_LANDED
