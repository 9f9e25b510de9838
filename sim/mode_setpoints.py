"""The setpoints of the vehicle's own auto modes: TAKEOFF, LAND and HOLD (and POSCTL).

The vehicle (``sim.vehicle``) decides the mode; this module says what each of these
modes flies, as PX4's flight tasks do for them (NED, SI units, rad):

- **TAKEOFF** (AUTO.TAKEOFF): climb at ``MPC_TKO_SPEED`` over the point where TAKEOFF
  began, to ``takeoff_target_d`` (the takeoff command's altitude; none given:
  ``MIS_TAKEOFF_ALT`` above the ground), keeping that heading: an altitude reference
  ``MPC_TKO_SPEED`` · 0.5 s ahead of the vehicle, with the climb rate as velocity
  feed-forward. Within 0.1 m of the altitude it is done, and the hold that follows is
  at the takeoff point and altitude (not where the switch happened).
- **LAND** (AUTO.LAND): descend at ``MPC_LAND_SPEED`` over the point where LAND began,
  keeping the heading; nothing once landed (idle until the disarm).
- **HOLD** (AUTO.LOITER) and POSCTL without sticks: hold the position and heading where
  HOLD began; entered at speed, brake along the path at ``MPC_ACC_HOR`` first
  (``sim.braking``) and hold where it stops, as PX4 does.

Contract: the vehicle calls :meth:`ModeSetpoints.mode_changed` at every mode change,
:meth:`~ModeSetpoints.armed` at every arming, :meth:`~ModeSetpoints.begin_land` when LAND
begins, and the mode's method at every control tick of that mode.
"""

from __future__ import annotations

from sim.braking import Brake
from sim.nav_state import NavState
from sim.setpoint import Setpoint
from sim.vehicle_params import VehicleParams

TAKEOFF_DONE_M = 0.1     # m below the takeoff altitude at which the climb is done
TAKEOFF_LEAD_S = 0.5     # s of climb the altitude reference leads the vehicle by


class ModeSetpoints:
    """The TAKEOFF, LAND and HOLD setpoints and their state (module docstring).

    ``takeoff_target_d`` (NED down, m) is the takeoff command's altitude, None for
    ``MIS_TAKEOFF_ALT``; the vehicle sets it and clears it at disarming.
    """

    def __init__(self) -> None:
        self.takeoff_target_d: float | None = None
        self._hold: Setpoint | None = None      # HOLD's pose; TAKEOFF's start while climbing
        self._brake: Brake | None = None        # HOLD's braking leg, while it lasts
        self._land_xy: tuple[float, float] | None = None

    def mode_changed(self) -> None:
        """A new mode: the next HOLD or TAKEOFF starts from where the vehicle is then."""
        self._hold = None
        self._brake = None

    def armed(self) -> None:
        """Armed: the next hold is where the vehicle is then."""
        self._hold = None

    def begin_land(self, xy_ne_m: tuple[float, float]) -> None:
        """LAND begins over ``xy_ne_m`` (north, east, m)."""
        self._land_xy = xy_ne_m

    def hold_at(self, sp: Setpoint) -> None:
        """HOLD holds ``sp`` (after :meth:`mode_changed`): a pose chosen by the vehicle."""
        self._hold = sp

    def takeoff(self, nav: NavState, ground_d_m: float,
                params: VehicleParams) -> tuple[Setpoint, bool]:
        """TAKEOFF's setpoint and whether the climb is done; once done, the setpoint is
        the hold at the takeoff point and altitude."""
        p = params
        target = self.takeoff_target_d if self.takeoff_target_d is not None \
            else ground_d_m - p.MIS_TAKEOFF_ALT
        if self._hold is None:
            self._hold = Setpoint(pos_ned_m=(nav.pos_ned_m[0], nav.pos_ned_m[1], target),
                                  yaw_rad=nav.yaw_rad)
        h = self._hold
        if nav.pos_ned_m[2] - target < TAKEOFF_DONE_M:
            return Setpoint(pos_ned_m=h.pos_ned_m, vel_ned_m_s=(0.0, 0.0, 0.0),
                            yaw_rad=h.yaw_rad), True
        # Climb at MPC_TKO_SPEED: a moving altitude reference ahead of the vehicle.
        d_ref = max(target, nav.pos_ned_m[2] - p.MPC_TKO_SPEED * TAKEOFF_LEAD_S)
        return Setpoint(pos_ned_m=(h.pos_ned_m[0], h.pos_ned_m[1], d_ref),
                        vel_ned_m_s=(0.0, 0.0, -p.MPC_TKO_SPEED), yaw_rad=h.yaw_rad), False

    def land(self, nav: NavState, landed: bool, params: VehicleParams) -> Setpoint | None:
        """LAND's setpoint; None once landed."""
        if self._land_xy is None:
            self._land_xy = nav.pos_ned_m[:2]
        if landed:
            return None  # idle on the ground until disarm
        return Setpoint(pos_ned_m=(self._land_xy[0], self._land_xy[1], nav.pos_ned_m[2]),
                        vel_ned_m_s=(0.0, 0.0, params.MPC_LAND_SPEED), yaw_rad=nav.yaw_rad)

    def hold(self, nav: NavState, params: VehicleParams) -> Setpoint:
        """HOLD's setpoint in the air: the braking leg while it lasts, then the pose."""
        if self._hold is None:
            if Brake.needed(nav.vel_ned_m_s):
                self._brake = Brake(nav.t_s, nav.pos_ned_m, nav.vel_ned_m_s, nav.yaw_rad,
                                    params.MPC_ACC_HOR)
                self._hold = self._brake.stop
            else:
                self._hold = Setpoint(pos_ned_m=nav.pos_ned_m, vel_ned_m_s=(0.0, 0.0, 0.0),
                                      yaw_rad=nav.yaw_rad)
        if self._brake is not None:
            sp = self._brake.setpoint(nav.t_s)
            if sp is not None:
                return sp
            self._brake = None
        return self._hold
