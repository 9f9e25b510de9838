"""The vehicle's mode logic: arming, PX4 modes and transitions, failsafe, land detector.

A :class:`Vehicle` decides, at every control tick, which setpoint the autopilot tracks:

- disarmed: motors off. Armed on the ground: motors idle until a mode commands a climb.
- HOLD (AUTO.LOITER): hold the position and heading where HOLD began.
- TAKEOFF (AUTO.TAKEOFF): climb at ``MPC_TKO_SPEED`` to ``MIS_TAKEOFF_ALT`` above the
  arming point, then switch to HOLD by itself.
- LAND (AUTO.LAND): descend at ``MPC_LAND_SPEED``; the land detector (on the estimate)
  declares "landed", and ``COM_DISARM_LAND`` seconds later the vehicle disarms. The
  mode stays LAND, as PX4's does.
- OFFBOARD: track the last valid external setpoint. Entering needs one received within
  ``COM_OF_LOSS_T``; losing the stream for that long fails over to HOLD.
- POSCTL: accepted as a mode (it is where PX4 boots); without sticks it holds like HOLD.

Commands answer with a :class:`CommandResult` carrying a reason a person can act on.
Arming checks (PX4-like): estimator healthy, landed, not moving, not in LAND; an armed
vehicle that has not taken off within ``COM_DISARM_PRFLT`` disarms itself.
Events (mode changes, failsafes, refusals) are appended to ``events`` for the MAVLink
layer's STATUSTEXT and the logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from sim.mission_items import FenceAreas, MissionState, NavItem
from sim.modes import FlightMode
from sim.records import record
from sim.setpoint import Setpoint


class Result(Enum):
    ACCEPTED = "accepted"
    DENIED = "denied"
    TEMPORARILY_REJECTED = "temporarily_rejected"
    FAILED = "failed"


@dataclass(frozen=True)
class CommandResult:
    result: Result
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return self.result is Result.ACCEPTED


ACCEPTED = CommandResult(Result.ACCEPTED)

# The modes the control tick tests, as module constants: looking an enum member up on its
# class goes through the enum's metaclass, a module constant is one dictionary lookup, and
# the tick makes five such tests 250 times a second (``tools/bench_sim.py --micro``).
_OFFBOARD, _TAKEOFF, _LAND = FlightMode.OFFBOARD, FlightMode.TAKEOFF, FlightMode.LAND


@dataclass
class VehicleParams:
    """PX4-named behaviour parameters (SI units; PX4 defaults)."""

    COM_OF_LOSS_T: float = 1.0        # s, offboard setpoint timeout
    MIS_TAKEOFF_ALT: float = 2.5      # m above the arming point
    MPC_TKO_SPEED: float = 1.5        # m/s climb in TAKEOFF
    MPC_LAND_SPEED: float = 0.7       # m/s descent in LAND
    COM_DISARM_LAND: float = 2.0      # s after touchdown
    COM_DISARM_PRFLT: float = 10.0    # s armed on the ground without taking off
    LNDMC_Z_VEL_MAX: float = 0.25     # m/s, land detector vertical speed
    LNDMC_XY_VEL_MAX: float = 0.5     # m/s, land detector horizontal speed


@dataclass(frozen=True)
class Event:
    t_s: float
    severity: str   # "info" | "warning" | "critical"
    text: str


@dataclass
class VehicleStatus:
    """Plain inspectable state."""

    armed: bool = False
    mode: FlightMode = FlightMode.HOLD
    landed: bool = True
    in_air_since_s: float | None = None
    landed_since_s: float | None = 0.0
    armed_at_s: float | None = None
    last_setpoint_s: float | None = None
    failsafe: bool = False
    took_off: bool = False   # since arming


@record
class NavState:
    """What the vehicle knows of itself at a control tick (from the estimate)."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    yaw_rad: float
    estimator_healthy: bool
    thrust_fraction: float   # last commanded thrust / hover thrust


class Vehicle:
    """Modes, arming and failsafes; ``setpoint(nav)`` is what the autopilot flies."""

    def __init__(self, params: VehicleParams | None = None) -> None:
        self.params = params or VehicleParams()
        self.status = VehicleStatus()
        self.events: list[Event] = []
        self.offboard_setpoint: Setpoint | None = None
        self.rejected_setpoints = 0
        self._hold_target: Setpoint | None = None
        self._takeoff_target_d: float | None = None
        self._land_xy: tuple[float, float] | None = None
        self._ground_d: float = 0.0
        self._nav: NavState | None = None
        self._low_motion_since: float | None = None
        # The mission and fence as uploaded (``load_mission`` / ``load_fence``), with the
        # ids MISSION_CURRENT reports (a new id on every completed upload or clear).
        self.mission: tuple[NavItem, ...] = ()
        self.mission_id = 0
        self.fence = FenceAreas()
        self.fence_id = 0
        self.mission_seq = 0                  # MAVLink seq of the current item
        self.mission_state = MissionState.NO_MISSION
        self.reached: list[int] = []          # seqs reached, in order (MISSION_ITEM_REACHED)

    # -- events -------------------------------------------------------------------------

    def _event(self, text: str, severity: str = "info") -> None:
        t = self._nav.t_s if self._nav else 0.0
        self.events.append(Event(t, severity, text))

    def _set_mode(self, mode: FlightMode, why: str = "") -> None:
        if mode is self.status.mode:
            return
        self.status.mode = mode
        self._hold_target = None
        if mode is FlightMode.LAND and self._nav:
            self._land_xy = self._nav.pos_ned_m[:2]
        self._event(f"mode {mode.px4_name}" + (f" ({why})" if why else ""),
                    "warning" if self.status.failsafe else "info")

    # -- commands -----------------------------------------------------------------------

    def arm(self, force: bool = False) -> CommandResult:
        st, nav = self.status, self._nav
        if st.armed:
            return ACCEPTED  # idempotent
        if not force:
            if st.mode is FlightMode.LAND:
                return self._refuse(Result.TEMPORARILY_REJECTED,
                                    "arming refused in AUTO.LAND: switch to Hold first")
            if nav is None or not nav.estimator_healthy:
                return self._refuse(Result.TEMPORARILY_REJECTED,
                                    "arming refused: estimator not ready")
            if not st.landed:
                return self._refuse(Result.TEMPORARILY_REJECTED, "arming refused: not landed")
            if math.hypot(*nav.vel_ned_m_s) > 0.3:
                return self._refuse(Result.TEMPORARILY_REJECTED, "arming refused: moving")
            if st.mode is FlightMode.OFFBOARD and not self._setpoint_fresh():
                return self._refuse(Result.TEMPORARILY_REJECTED,
                                    "arming refused: no offboard setpoint")
        st.armed = True
        st.armed_at_s = nav.t_s if nav else 0.0
        st.failsafe = False
        st.took_off = False
        self._ground_d = nav.pos_ned_m[2] if nav else 0.0
        self._hold_target = None
        self._event("armed" + (" (forced)" if force else ""))
        return ACCEPTED

    def disarm(self, force: bool = False) -> CommandResult:
        st = self.status
        if not st.armed:
            return ACCEPTED
        if not st.landed and not force:
            return self._refuse(Result.DENIED, "disarm refused: in the air (use force/kill)")
        self._disarm("disarmed" + (" (forced)" if force else ""))
        return ACCEPTED

    def set_mode(self, mode: FlightMode) -> CommandResult:
        st = self.status
        if mode is st.mode:
            return ACCEPTED
        if mode is FlightMode.OFFBOARD and not self._setpoint_fresh():
            return self._refuse(Result.TEMPORARILY_REJECTED,
                                "OFFBOARD refused: no setpoint within COM_OF_LOSS_T")
        if mode is FlightMode.TAKEOFF:
            return self.takeoff()
        if mode is FlightMode.LAND:
            return self.land()
        st.failsafe = False
        self._set_mode(mode)
        return ACCEPTED

    def takeoff(self, altitude_m: float | None = None) -> CommandResult:
        st, p = self.status, self.params
        if not st.armed:
            return self._refuse(Result.TEMPORARILY_REJECTED, "takeoff refused: not armed")
        if not st.landed:
            return self._refuse(Result.TEMPORARILY_REJECTED, "takeoff refused: already flying")
        alt = p.MIS_TAKEOFF_ALT if altitude_m is None or not math.isfinite(altitude_m) \
            else altitude_m
        if not 0.5 <= alt <= 100.0:
            return self._refuse(Result.DENIED, f"takeoff refused: altitude {alt} m out of "
                                                "0.5..100 m")
        self._takeoff_target_d = self._ground_d - alt
        self._set_mode(FlightMode.TAKEOFF)
        return ACCEPTED

    def land(self) -> CommandResult:
        self._set_mode(FlightMode.LAND)
        return ACCEPTED

    def load_mission(self, items: tuple[NavItem, ...], mission_id: int) -> None:
        """Replace the mission (a completed upload, or ``()`` for a clear)."""
        self.mission = tuple(items)
        self.mission_id = mission_id
        self.mission_seq = items[0].seq if items else 0
        self.mission_state = MissionState.NOT_STARTED if items else MissionState.NO_MISSION

    def load_fence(self, fence: FenceAreas, fence_id: int) -> None:
        """Replace the geofence areas (a completed FENCE upload, or empty for a clear)."""
        self.fence = fence
        self.fence_id = fence_id

    def set_mission_current(self, seq: int) -> CommandResult:
        """Make item ``seq`` the current one (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT)."""
        if not any(item.seq == seq for item in self.mission):
            return CommandResult(Result.DENIED, f"no mission item {seq}")
        self.mission_seq = seq
        return ACCEPTED

    def set_offboard_setpoint(self, sp: Setpoint, t_s: float) -> CommandResult:
        reason = sp.validate()
        if reason:
            self.rejected_setpoints += 1
            return CommandResult(Result.DENIED, f"setpoint rejected: {reason}")
        self.offboard_setpoint = sp
        self.status.last_setpoint_s = t_s
        return ACCEPTED

    def _refuse(self, result: Result, reason: str) -> CommandResult:
        self._event(reason, "warning")
        return CommandResult(result, reason)

    def _setpoint_fresh(self) -> bool:
        st, nav = self.status, self._nav
        if st.last_setpoint_s is None or self.offboard_setpoint is None:
            return False
        now = nav.t_s if nav else st.last_setpoint_s
        return now - st.last_setpoint_s <= self.params.COM_OF_LOSS_T

    def _disarm(self, why: str) -> None:
        st = self.status
        st.armed = False
        st.armed_at_s = None
        self._takeoff_target_d = None
        self._event(why)

    # -- the control tick ---------------------------------------------------------------

    def update(self, nav: NavState) -> Setpoint | None:
        """Run mode logic for this tick; the setpoint to fly, or None (motors off/idle)."""
        self._nav = nav
        st, p = self.status, self.params
        self._land_detector(nav)
        if not st.armed:
            return None
        if st.mode is _OFFBOARD and not self._setpoint_fresh():
            st.failsafe = True
            self._set_mode(FlightMode.HOLD, "offboard setpoint lost: failsafe")
        if st.landed and not st.took_off and st.armed_at_s is not None \
                and nav.t_s - st.armed_at_s > p.COM_DISARM_PRFLT \
                and st.mode not in (_TAKEOFF, _OFFBOARD):
            self._disarm("auto-disarmed: no takeoff within COM_DISARM_PRFLT")
            return None
        if st.mode is _LAND and st.landed and st.landed_since_s is not None \
                and st.in_air_since_s is None and nav.t_s - st.landed_since_s > p.COM_DISARM_LAND:
            self._disarm("landed: auto-disarmed")
            return None
        return self._mode_setpoint(nav)

    def _mode_setpoint(self, nav: NavState) -> Setpoint | None:
        st, p = self.status, self.params
        mode = st.mode
        if mode is _OFFBOARD:
            return self.offboard_setpoint
        if mode is _TAKEOFF:
            target = self._takeoff_target_d if self._takeoff_target_d is not None \
                else self._ground_d - p.MIS_TAKEOFF_ALT
            if self._hold_target is None:
                self._hold_target = Setpoint(pos_ned_m=(nav.pos_ned_m[0], nav.pos_ned_m[1],
                                                        target), yaw_rad=nav.yaw_rad)
            h = self._hold_target
            if nav.pos_ned_m[2] - target < 0.1:
                self._set_mode(FlightMode.HOLD, "takeoff altitude reached")
                # Hold at the takeoff point and altitude, not where the switch happened.
                self._hold_target = Setpoint(pos_ned_m=h.pos_ned_m, vel_ned_m_s=(0.0, 0.0, 0.0),
                                             yaw_rad=h.yaw_rad)
                return self._hold_target
            # Climb at MPC_TKO_SPEED: a moving altitude reference ahead of the vehicle.
            d_ref = max(target, nav.pos_ned_m[2] - p.MPC_TKO_SPEED * 0.5)
            return Setpoint(pos_ned_m=(h.pos_ned_m[0], h.pos_ned_m[1], d_ref),
                            vel_ned_m_s=(0.0, 0.0, -p.MPC_TKO_SPEED), yaw_rad=h.yaw_rad)
        if mode is _LAND:
            if self._land_xy is None:
                self._land_xy = nav.pos_ned_m[:2]
            if st.landed:
                return None  # idle on the ground until disarm
            return Setpoint(pos_ned_m=(self._land_xy[0], self._land_xy[1], nav.pos_ned_m[2]),
                            vel_ned_m_s=(0.0, 0.0, p.MPC_LAND_SPEED), yaw_rad=nav.yaw_rad)
        # HOLD and POSCTL: hold where we are (in the air), or idle on the ground.
        if st.landed and st.in_air_since_s is None:
            return None
        if self._hold_target is None:
            self._hold_target = Setpoint(pos_ned_m=nav.pos_ned_m, vel_ned_m_s=(0.0, 0.0, 0.0),
                                         yaw_rad=nav.yaw_rad)
        return self._hold_target

    def _land_detector(self, nav: NavState) -> None:
        """Landed: near the ground altitude, slow, and little thrust asked, for 0.5 s."""
        st, p = self.status, self.params
        near_ground = nav.pos_ned_m[2] > self._ground_d - 0.15
        slow = abs(nav.vel_ned_m_s[2]) < p.LNDMC_Z_VEL_MAX and \
            math.hypot(nav.vel_ned_m_s[0], nav.vel_ned_m_s[1]) < p.LNDMC_XY_VEL_MAX
        low_thrust = nav.thrust_fraction < 0.9 or not st.armed
        if near_ground and slow and low_thrust:
            if self._low_motion_since is None:
                self._low_motion_since = nav.t_s
            if not st.landed and nav.t_s - self._low_motion_since >= 0.5:
                st.landed = True
                st.landed_since_s = nav.t_s
                st.in_air_since_s = None
                self._event("landing detected")
        else:
            self._low_motion_since = None
            if st.landed and st.armed and not near_ground:
                st.landed = False
                st.landed_since_s = None
                st.in_air_since_s = nav.t_s
                st.took_off = True
                self._event("takeoff detected")
